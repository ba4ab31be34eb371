#pragma once
// Every frame of a set of episodes as tensors, and the chunked batches the GLC-Critic reads.
// Observations are concatenated over episodes ([N_total, ...]); a batch gathers them with
// one index_select per key from index tensors computed in blocks, never frame by frame.
// Learning code only (includes LibTorch).
#include <torch/torch.h>

#include <map>
#include <string>
#include <vector>

#include "critic/glc_critic.h"
#include "data/episode.h"
#include "targets/target_labels.h"

namespace pace {

// A piece of one episode: centres start .. start + chunk_len - 1 (those outside the episode
// are padding, flagged invalid).
struct FrameChunk {
  int64_t episode = 0;  // index into CriticFrames
  int64_t start = 0;    // may be negative (a randomly offset first chunk)
};

struct CriticBatch {
  CriticInput input;
  torch::Tensor valid;      // [N] bool: the centre is a real frame
  torch::Tensor frame;      // [N] int64: global frame index of each centre (clamped)
  torch::Tensor cost_norm;  // [N] normalised eq (2) target
  torch::Tensor phase;      // [N] int64, -1 unknown
  torch::Tensor progress;   // [N] float, NaN unknown
};

// Chunks [begin, end) of `batch`: views of its tensors, no copies.
CriticBatch slice_chunks(const CriticBatch& batch, int64_t begin, int64_t end);

class CriticFrames {
 public:
  // head_of_task maps task_id to the critic's head index; every episode's task must be there.
  // Progress labels are the store's, or derived from the phases (targets/phase_progress.h)
  // when an episode has none. `file` names the source in errors.
  CriticFrames(const std::vector<const Episode*>& episodes, const nn::ObservationLayout& layout,
               const RemainingCostModel& cost_model, const std::map<int64_t, int64_t>& head_of_task,
               const CriticConfig& config, const std::string& file = "");

  int64_t num_episodes() const { return static_cast<int64_t>(infos_.size()); }
  int64_t num_frames() const { return total_; }
  const EpisodeInfo& info(int64_t episode) const { return infos_.at(static_cast<size_t>(episode)); }
  int64_t length(int64_t episode) const { return lengths_vec_.at(static_cast<size_t>(episode)); }
  int64_t offset(int64_t episode) const { return offsets_vec_.at(static_cast<size_t>(episode)); }

  // Chunks covering every frame of an episode, the first starting at -shift (0 <= shift < L).
  std::vector<FrameChunk> chunks_of(int64_t episode, int64_t chunk_len, int64_t shift = 0) const;
  CriticBatch batch(const std::vector<FrameChunk>& chunks, int64_t chunk_len, int64_t context) const;
  // Vector observations of the given episodes, [frames, D] per key: for the encoder's
  // standardisation.
  std::map<std::string, torch::Tensor> vector_obs(const std::vector<int64_t>& episodes) const;
  // Per-head maximum cost, to turn normalised errors into return units: [heads].
  torch::Tensor max_cost_by_head() const { return max_cost_by_head_; }

 private:
  nn::ObservationLayout layout_;
  std::vector<EpisodeInfo> infos_;
  std::vector<int64_t> lengths_vec_, offsets_vec_;
  int64_t total_ = 0;
  torch::Tensor lengths_, offsets_;                    // [E] int64
  std::map<std::string, torch::Tensor> obs_;           // [N_total, D] float or [N_total, H, W, 3] uint8
  torch::Tensor instruction_of_frame_;                 // [N_total] int64 row of instruction_table_
  torch::Tensor instruction_table_;                    // [E, max_words] int64
  torch::Tensor head_, cost_norm_, phase_, progress_;  // [N_total]
  torch::Tensor max_cost_by_head_;
};

}  // namespace pace

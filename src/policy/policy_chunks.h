#pragma once
// Training samples of the policy: one action chunk starting at every frame of every episode,
// a_t .. a_{t+H-1}, padded past the episode's end by repeating its last action, with a mask
// that marks the padding (the loss skips it). Observations are those of the chunk's first
// frame. Everything lives in concatenated tensors; a batch is a handful of index_selects.
// Learning code only.
#include <torch/torch.h>

#include <map>
#include <string>
#include <vector>

#include "core/rng.h"
#include "data/episode.h"
#include "nn/observation_layout.h"
#include "policy/objectives.h"

namespace pace {

class PolicyChunks {
 public:
  // conditions: per demo name, the labels' `condition` column (values of Condition), or empty
  // (all none). Episodes must offer every key of the layout with its shape; `file` names the
  // data in errors.
  PolicyChunks(const std::vector<const Episode*>& episodes, const nn::ObservationLayout& layout, int64_t chunk_len,
               int64_t instruction_vocab, int64_t max_words,
               const std::map<std::string, std::vector<int16_t>>& conditions, const std::string& file = "");

  int64_t num_frames() const { return total_; }
  int64_t num_tasks() const { return static_cast<int64_t>(task_ids_.size()); }
  const std::vector<int64_t>& task_ids() const { return task_ids_; }  // dense index -> task_id
  int64_t count_condition(int64_t condition) const;

  // Chunks starting at the given global frames; actions are raw (not standardised).
  PolicyBatch batch(const torch::Tensor& frames) const;
  // A data-parallel rank's view of the global batch at `frames`: the labels of all of it and
  // its rows [begin, end), whose chunks batch(frames[begin:end]) holds.
  BatchShard shard(const torch::Tensor& frames, int64_t begin, int64_t end) const;
  // Observations of the given global frames (for sampling from data states).
  nn::ObsBatch observations(const torch::Tensor& frames) const;
  const torch::Tensor& actions() const { return actions_; }  // [N_total, A]
  const torch::Tensor& demo() const { return demo_; }        // [N_total] bool: frame of a demonstration
  const torch::Tensor& success() const { return success_; }  // [N_total] bool: its episode succeeded
  // Vector observations of every frame, [N_total, D] per key: for the encoder's standardisation.
  std::map<std::string, torch::Tensor> vector_obs() const;

 private:
  nn::ObservationLayout layout_;
  int64_t chunk_len_ = 0;
  int64_t total_ = 0;
  std::vector<int64_t> task_ids_;
  std::map<std::string, torch::Tensor> obs_;  // [N_total, ...]
  torch::Tensor actions_;                      // [N_total, A] float
  torch::Tensor last_frame_;                   // [N_total] int64: global index of the episode's last frame
  torch::Tensor episode_of_frame_;             // [N_total] int64
  torch::Tensor instruction_table_;            // [E, max_words] int64 (defined iff the layout reads it)
  torch::Tensor condition_, task_, demo_, success_;  // [N_total]
};

// The chunk starts of each training batch: epochs over seeded permutations of frame groups,
// each group giving a fixed number of starts per batch. One group of every frame is plain
// minibatch SGD over E_{i~D} (demo_fraction 0, the default). demo_fraction > 0 on a set that
// holds demonstration and other frames splits them: round(f * B) demonstration starts per
// batch (at least 1, at most B - 1; a group smaller than its share gives all of its frames)
// and the rest from the other frames, whatever the mix of the set.
class ChunkStartSampler {
 public:
  // unconditional_batch > 0 appends that many starts to every batch, a group of their own over
  // every frame or, with `successes_only`, the frames of successful episodes: the
  // unconditional term's own batch (PolicyConfig::unconditional_batch; PolicyBatch's
  // unconditional_only rows).
  ChunkStartSampler(const PolicyChunks& chunks, int64_t batch_size, double demo_fraction, uint64_t seed,
                    int64_t unconditional_batch = 0, bool successes_only = false);
  torch::Tensor next();  // [B] int64 global frame indices
  // Starts per batch of each group: {all} or {demonstrations, others}, then the unconditional
  // term's own group if any.
  std::vector<int64_t> per_batch() const;
  int64_t unconditional_only() const { return unconditional_only_; }  // the last starts of a batch that are its own

 private:
  struct Group {
    std::vector<int64_t> order;
    size_t per_batch = 0;
    size_t cursor = 0;
  };
  void add_group(std::vector<int64_t> frames, int64_t per_batch);
  void add_main_groups(const PolicyChunks& chunks, int64_t batch_size, double demo_fraction);
  Rng rng_;
  std::vector<Group> groups_;
  int64_t unconditional_only_ = 0;
};

}  // namespace pace

#pragma once
// Two-stage training of the GLC-Critic. Learning code only (includes LibTorch).
//   Stage 1, eq (8): L = CE(softmax(l_raw), two-hot(C)) + alpha_z CE(z, phase)
//                        + alpha_p smoothL1(p, progress), unknown labels masked out;
//                    trains E_v, TempEnc, MLP_m, MLP_p, F_theta and the phase / progress heads.
//   Stage 2, eq (9): L = (C_hat - C)^2 with everything of stage 1 frozen; trains G_psi (and
//                    lambda when learned).
// AdamW, seeded chunk order, early stopping on the validation loss (the best epoch's weights
// are restored), a non-finite loss is a pace::Error before anything is written.
#include <torch/torch.h>

#include <vector>

#include "core/rng.h"
#include "critic/critic.h"
#include "critic/critic_frames.h"
#include "critic/glc_critic.h"
#include "dist/process_group.h"
#include "dist/tensor_collectives.h"
#include "nn/data_parallel_shards.h"
#include "nn/fused_adamw.h"
#include "nn/train_step.h"

namespace pace {

struct Stage1Losses {
  torch::Tensor total, cost, phase, progress;  // scalars; phase / progress 0 when masked out entirely
};

// How many frames each mean of a loss runs over in the whole global batch. A data-parallel
// rank holds part of the batch: it sums its frames' terms and divides by these counts, so
// that the ranks' losses add up to the one-process means.
struct GlobalFrameCounts {
  double valid = 0.0;           // real centres (L_cost, eq (9))
  double phase_known = 0.0;     // real centres with a phase label (L_phase)
  double progress_known = 0.0;  // real centres with a progress label (L_progress)
};
GlobalFrameCounts local_frame_counts(const CriticBatch& batch);

// Without `global`, the means over `batch`; with it, this batch's share of the global means.
Stage1Losses stage1_losses(const CriticOutput& out, const CriticBatch& batch, const CriticConfig& config,
                           const GlobalFrameCounts* global = nullptr);
torch::Tensor stage2_loss(const CriticOutput& out, const CriticBatch& batch, const GlobalFrameCounts* global = nullptr);

class CriticTrainer {
 public:
  // With `group`, data-parallel: every rank constructs the trainer with the same model, frames
  // and episodes; each evaluates its contiguous share of every batch's chunks (and of the
  // validation passes), the gradients are summed, and run() returns on every rank the
  // weights and log of one process, up to float summation order.
  // Without a group and with config.threads = N > 1, the same sharing runs in-process: N
  // contiguous shards of every batch's chunks (and of the validation passes) on N threads and
  // N replicas of the model (nn/data_parallel_shards.h), LibTorch's own pool held at 1 thread
  // while the trainer lives. Stage 1 with dropout > 0 stays on one thread: dropout draws from
  // LibTorch's global generator, which shards would share in thread order.
  CriticTrainer(GlcCritic model, const CriticFrames& frames, std::vector<int64_t> train_episodes,
                std::vector<int64_t> valid_episodes, const CriticConfig& config, dist::ProcessGroup* group = nullptr);

  // Every optimiser step goes through nn::TrainStep with this hook (e.g. a gradient all-reduce).
  void set_gradient_hook(nn::GradientHook hook) { gradient_hook_ = std::move(hook); }
  // One optimiser step on one batch; returns the loss.
  double stage1_step(const CriticBatch& batch);
  // Freezes everything but G_psi (+ lambda) and sets up the stage-2 optimiser.
  void begin_stage2();
  double stage2_step(const CriticBatch& batch);

  // Both stages with early stopping; one log entry per epoch.
  std::vector<CriticEpochLog> run(bool progress_bar);
  // Mean loss of a stage and MAE in return units (C_raw in stage 1, C_hat in stage 2) over
  // the given episodes, without gradients.
  std::pair<double, double> evaluate(int stage, const std::vector<int64_t>& episodes);
  // The shuffled training batches of one epoch.
  std::vector<std::vector<FrameChunk>> epoch_batches();
  // Time spent in the gradient all-reduce so far (0 in one process).
  double all_reduce_s() const { return all_reduce_ ? all_reduce_->total_seconds() : 0.0; }
  int64_t all_reduce_steps() const { return all_reduce_ ? all_reduce_->calls() : 0; }
  // In-process shards per step (1: unsharded).
  int shards() const { return shard_threads_ ? shard_threads_->shards() : 1; }

 private:
  // One optimiser step of `stage` on the global batch `chunks` (this rank's share with a group).
  double train_step(int stage, const std::vector<FrameChunk>& chunks);
  std::vector<CriticEpochLog> run_stage(int stage, int epochs, bool progress_bar);
  void check_finite(double loss, int stage, const char* where) const;
  // Forward and backward of `batch` in in-process shards; the master's gradients end up the
  // batch's; returns the loss.
  double sharded_gradient(int stage, const CriticBatch& batch);
  bool sharded(int stage) const { return shard_threads_ && (stage == 2 || config_.dropout == 0.0); }

  GlcCritic model_;
  const CriticFrames& frames_;
  std::vector<int64_t> train_, valid_;
  CriticConfig config_;
  Rng rng_;
  std::unique_ptr<nn::FusedAdamW> optimizer_;
  nn::GradientHook gradient_hook_;
  dist::ProcessGroup* group_ = nullptr;
  std::unique_ptr<dist::GradientAllReduce> all_reduce_;
  const GlobalFrameCounts* shard_counts_ = nullptr;  // set during a data-parallel step
  std::unique_ptr<nn::ShardThreads> shard_threads_;  // in-process shards, threads > 1
  std::unique_ptr<nn::ShardReplicas<GlcCritic>> replicas_;
  int stage_ = 1;
  int epoch_ = 0;
};

}  // namespace pace

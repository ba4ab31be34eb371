#pragma once
// Tensor collectives over a ProcessGroup for learning code (includes LibTorch).
//
//   GradientAllReduce sync(group);                  // nn::TrainStep's after_backward hook
//   nn::TrainStep step{&optimizer, params, clip, sync.hook()};
#include <torch/torch.h>

#include <cstdint>
#include <string>
#include <vector>

#include "dist/process_group.h"
#include "nn/train_step.h"

namespace pace::dist {

// Sums the tensors over ranks in place. Tensors are packed into flat float32 buckets of at
// most `bucket_bytes` (one collective per bucket, as DDP's reducer does, instead of one per
// tensor). Every rank passes tensors of the same shapes in the same order.
void all_reduce_sum(ProcessGroup& group, const std::vector<torch::Tensor>& tensors, const std::string& what,
                    int64_t bucket_bytes = int64_t{25} << 20);

// Rank `root`'s values of the tensors on every rank, in place, bucketed like all_reduce_sum.
void broadcast(ProcessGroup& group, const std::vector<torch::Tensor>& tensors, int root, const std::string& what,
               int64_t bucket_bytes = int64_t{25} << 20);

// The gradient hook of a data-parallel step. Each rank's loss is its shard's share of the
// global batch's loss (the shares sum to the one-process loss), so the gradients are SUMMED,
// not averaged. A parameter whose gradient is undefined on every rank stays undefined (the
// optimiser skips it, as in one process); defined on some ranks only, the others add zeros.
class GradientAllReduce {
 public:
  explicit GradientAllReduce(ProcessGroup& group, int64_t bucket_bytes = int64_t{25} << 20)
      : group_(&group), bucket_bytes_(bucket_bytes) {}
  void operator()(const std::vector<torch::Tensor>& parameters);
  nn::GradientHook hook() {
    return [this](const std::vector<torch::Tensor>& parameters) { (*this)(parameters); };
  }
  double total_seconds() const { return total_s_; }  // time spent in the hook so far
  int64_t calls() const { return calls_; }

 private:
  ProcessGroup* group_;
  int64_t bucket_bytes_;
  double total_s_ = 0.0;
  int64_t calls_ = 0;
};

}  // namespace pace::dist

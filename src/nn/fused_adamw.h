#pragma once
// AdamW with each parameter tensor's update in one fused pass (nn/adamw_kernel.h) instead of
// LibTorch's nine operators per tensor, and, given the trainer's shard threads, the passes
// shared out over them; the same for gradient-norm clipping. Issue 14: in a policy training
// step the optimiser and the clipping were ~0.5 ms of ~6.6 ms at one thread, and serial while
// the forward and backward passes ran on two (nn/data_parallel_shards.h).
//
// Same options, parameter groups and semantics as torch::optim::AdamW of LibTorch 1.13 with
// amsgrad off: decoupled weight decay, a step count per parameter, a parameter without a
// gradient skipped. Numerics: the same formula element by element; only the rounding of
// fused multiply-adds the compiler may form can differ (tests/nn/test_fused_adamw.cpp compares
// against torch::optim::AdamW). Learning code only (includes LibTorch).
#include <torch/torch.h>

#include <unordered_map>
#include <vector>

namespace pace::nn {

class ShardThreads;

class FusedAdamW : public torch::optim::Optimizer {
 public:
  FusedAdamW(std::vector<torch::optim::OptimizerParamGroup> groups,
             torch::optim::AdamWOptions defaults = torch::optim::AdamWOptions());
  explicit FusedAdamW(std::vector<torch::Tensor> parameters,
                      torch::optim::AdamWOptions defaults = torch::optim::AdamWOptions());

  // Closure as in torch::optim::Optimizer; amsgrad is refused (a pace::Error) at construction.
  torch::Tensor step(LossClosure closure = nullptr) override;

  // Shares each step's passes out over these threads (nullptr: the caller's thread). The
  // result does not depend on it: every element is updated by the same arithmetic.
  void set_threads(ShardThreads* threads) { threads_ = threads; }
  ShardThreads* threads() const { return threads_; }

 private:
  struct State {
    torch::Tensor exp_avg, exp_avg_sq;
    int64_t step = 0;
  };
  std::unordered_map<const c10::TensorImpl*, State> states_;
  ShardThreads* threads_ = nullptr;
};

// torch::nn::utils::clip_grad_norm_ with norm type 2: the 2-norm of all gradients together;
// when max_norm / (norm + 1e-6) < 1 every gradient is multiplied by it. One pass per gradient
// (squares summed in double), shared out over `threads` when given. Returns the norm.
double clip_grad_norm(const std::vector<torch::Tensor>& parameters, double max_norm,
                      ShardThreads* threads = nullptr);

}  // namespace pace::nn

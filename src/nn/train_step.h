#pragma once
// One optimiser update, the seam that the critic's and the policy's trainers both go through:
//   zero the gradients, loss = compute_loss() on this process's batch, backward,
//   after_backward(parameters), clip the gradient norm, step.
// A data-parallel layer (src/dist/) plugs in here: it shards the batches its caller draws and
// averages the gradients across ranks in `after_backward` (all-reduce), so every rank takes
// the same step. Learning code only (includes LibTorch).
#include <torch/torch.h>

#include <functional>
#include <vector>

#include "nn/fused_adamw.h"

namespace pace::nn {

// The gradient buffer of `parameter` for a pass that writes the gradient itself, not adding to it
// (a step through TrainStep::with_gradient): the one it has if contiguous, else a new one of its
// shape. The contents are whatever was there: the caller writes every element.
inline float* gradient_to_write(const torch::Tensor& parameter) {
  torch::Tensor& grad = parameter.mutable_grad();
  if (!grad.defined() || !grad.is_contiguous() || grad.sizes() != parameter.sizes())
    grad = torch::empty_like(parameter, torch::MemoryFormat::Contiguous);
  return grad.data_ptr<float>();
}

// Sees the trained parameters between backward and the step; empty: one process.
using GradientHook = std::function<void(const std::vector<torch::Tensor>& parameters)>;

struct TrainStep {
  // The clipping's passes are shared out over the optimiser's shard threads (set_threads).
  FusedAdamW* optimizer = nullptr;
  std::vector<torch::Tensor> parameters;  // the parameters the optimizer trains (clipped, handed to the hook)
  double grad_clip = 0.0;                 // max gradient norm, 0 = off
  GradientHook after_backward;

  // One update; returns the loss's value (the caller decides what a non-finite one means).
  double operator()(const std::function<torch::Tensor()>& compute_loss) const {
    optimizer->zero_grad();
    torch::Tensor loss = compute_loss();
    loss.backward();
    return update(loss.item<double>());
  }
  // The same update where `compute_gradient` writes every parameter's gradient itself, not
  // adding to what was there (in-process shards: ShardReplicas::reduce_gradients; the policy's
  // objective_gradient), and returns the loss's value: no zero fill before it.
  double with_gradient(const std::function<double()>& compute_gradient) const { return update(compute_gradient()); }

 private:
  // After the gradient: the hook, the clipping and the optimiser's step.
  double update(double loss) const {
    if (after_backward) after_backward(parameters);
    if (grad_clip > 0.0) clip_grad_norm(parameters, grad_clip, optimizer->threads());
    optimizer->step();
    return loss;
  }
};

}  // namespace pace::nn

#pragma once
// The element-wise arithmetic of one AdamW update (Loshchilov & Hutter; LibTorch 1.13's
// torch::optim::AdamW, amsgrad off) and of gradient-norm clipping, over raw float arrays in one
// pass each. LibTorch's AdamW runs about nine operators per parameter tensor, each a dispatch
// and a pass over memory; for the policy's 24 small tensors that was ~0.4 ms of a ~6.6 ms
// training step, serial at any thread count (issue 14). No LibTorch here: nn/fused_adamw.h
// drives these loops over the tensors' storage.
#include <cstdint>

namespace pace::nn {

// The scalars of one parameter tensor's update at step t (LibTorch's order of operations):
//   p     <- p * (1 - lr * weight_decay)                        (decoupled weight decay)
//   m     <- beta1 * m + (1 - beta1) * g
//   v     <- beta2 * v + (1 - beta2) * g * g
//   p     <- p - (lr / (1 - beta1^t)) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps)
struct AdamWStepScalars {
  float decay = 1.0f;           // 1 - lr * weight_decay
  float beta1 = 0.9f, one_minus_beta1 = 0.1f;
  float beta2 = 0.999f, one_minus_beta2 = 0.001f;
  float sqrt_bias_correction2 = 1.0f;  // sqrt(1 - beta2^t)
  float eps = 1e-8f;
  float neg_step_size = 0.0f;   // -lr / (1 - beta1^t)
};

// One update of elements [0, n): p, m and v in place, g read.
void adamw_update(float* p, const float* g, float* m, float* v, int64_t n, const AdamWStepScalars& s);

// sum x_i^2 in double (the squared 2-norm of a gradient).
double sum_of_squares(const float* x, int64_t n);

// x_i <- x_i * factor.
void scale_in_place(float* x, int64_t n, float factor);

}  // namespace pace::nn

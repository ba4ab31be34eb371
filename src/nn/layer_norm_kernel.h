#pragma once
// LayerNorm over the last dimension, forward and backward, as plain loops (the policy's
// graph-free training step, policy/graph_free_objective.h): y = x_hat gamma + beta with
// x_hat = (x - mean) / sqrt(var + eps), the mean and the biased variance over each row, as
// torch::nn::LayerNorm. The row statistics are summed in double, so the values equal LibTorch's
// within float rounding, not bit for bit (tests/nn/test_layer_norm_kernel.cpp). The critic's
// inference-only LayerNorm with its residual is nn/temporal_encoder_kernel.h's: it keeps no
// x_hat and has no backward. Torch-free.
#include <cstdint>

namespace pace::nn {

// x, y, x_hat [rows, cols] contiguous (y may be x); rstd [rows] gets 1 / sqrt(var + eps).
// x_hat and rstd are what the backward reads.
void layer_norm_forward(const float* x, int64_t rows, int64_t cols, const float* gamma, const float* beta, float eps,
                        float* y, float* x_hat, float* rstd);

// From grad_y [rows, cols]: grad_x [rows, cols] (may be grad_y), grad_gamma and grad_beta [cols]
// (written, not added): grad_x = rstd (g - mean(g) - x_hat mean(g x_hat)) with g = grad_y gamma.
void layer_norm_backward(const float* grad_y, const float* x_hat, const float* rstd, const float* gamma, int64_t rows,
                         int64_t cols, float* grad_x, float* grad_gamma, float* grad_beta);

}  // namespace pace::nn

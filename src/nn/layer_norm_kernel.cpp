#include "nn/layer_norm_kernel.h"

#include <algorithm>
#include <cmath>

namespace pace::nn {

void layer_norm_forward(const float* x, int64_t rows, int64_t cols, const float* gamma, const float* beta, float eps,
                        float* y, float* x_hat, float* rstd) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x + r * cols;
    double sum = 0.0;
    for (int64_t c = 0; c < cols; ++c) sum += xr[c];
    const double mean = sum / static_cast<double>(cols);
    double squares = 0.0;
    for (int64_t c = 0; c < cols; ++c) squares += (xr[c] - mean) * (xr[c] - mean);
    const auto inv = static_cast<float>(1.0 / std::sqrt(squares / static_cast<double>(cols) + eps));
    const auto m = static_cast<float>(mean);
    float* hr = x_hat + r * cols;
    float* yr = y + r * cols;
    for (int64_t c = 0; c < cols; ++c) {
      hr[c] = (xr[c] - m) * inv;
      yr[c] = hr[c] * gamma[c] + beta[c];
    }
    rstd[r] = inv;
  }
}

void layer_norm_backward(const float* grad_y, const float* x_hat, const float* rstd, const float* gamma, int64_t rows,
                         int64_t cols, float* grad_x, float* grad_gamma, float* grad_beta) {
  std::fill(grad_gamma, grad_gamma + cols, 0.0f);
  std::fill(grad_beta, grad_beta + cols, 0.0f);
  const double inv_cols = 1.0 / static_cast<double>(cols);
  for (int64_t r = 0; r < rows; ++r) {
    const float* gr = grad_y + r * cols;
    const float* hr = x_hat + r * cols;
    double sum_g = 0.0, sum_gh = 0.0;
    for (int64_t c = 0; c < cols; ++c) {
      grad_gamma[c] += gr[c] * hr[c];
      grad_beta[c] += gr[c];
      const float g = gr[c] * gamma[c];
      sum_g += g;
      sum_gh += static_cast<double>(g) * hr[c];
    }
    const auto mean_g = static_cast<float>(sum_g * inv_cols), mean_gh = static_cast<float>(sum_gh * inv_cols);
    float* xr = grad_x + r * cols;
    for (int64_t c = 0; c < cols; ++c) xr[c] = rstd[r] * (gr[c] * gamma[c] - mean_g - hr[c] * mean_gh);
  }
}

}  // namespace pace::nn

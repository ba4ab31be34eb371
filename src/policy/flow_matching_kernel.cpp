#include "policy/flow_matching_kernel.h"

#include <algorithm>

namespace pace {

void interpolate_noise_and_data(const float* actions, const float* eps, const float* tau, int64_t M, int64_t per_term,
                                float* a_tau, int64_t ld_out) {
  for (int64_t i = 0; i < M; ++i) {
    const float t = tau[i], one_minus_t = 1.0f - t;
    const float* a = actions + i * per_term;
    const float* e = eps + i * per_term;
    float* out = a_tau + i * ld_out;
    for (int64_t j = 0; j < per_term; ++j) out[j] = one_minus_t * e[j] + t * a[j];
  }
}

double flow_matching_loss_forward(const float* v, const float* actions, const float* eps, const float* mask,
                                  const float* weight, int64_t M, int64_t H, int64_t A, float* diff, float* scale,
                                  float* terms) {
  double loss = 0.0;
  for (int64_t m = 0; m < M; ++m) {
    float masked = 0.0f, real_steps = 0.0f;
    for (int64_t h = 0; h < H; ++h) {
      const int64_t row = (m * H + h) * A;
      float sq = 0.0f;
      for (int64_t a = 0; a < A; ++a) {
        const float d = v[row + a] - (actions[row + a] - eps[row + a]);  // v - (a - eps), eq (12)
        diff[row + a] = d;
        sq += d * d;
      }
      masked += mask[m * H + h] * (sq / static_cast<float>(A));  // mean over A, then the mask
      real_steps += mask[m * H + h];
    }
    const float denom = std::max(real_steps, 1.0f);
    terms[m] = masked / denom;
    scale[m] = weight[m] / denom;
    loss += static_cast<double>(weight[m]) * terms[m];
  }
  return loss;
}

void flow_matching_loss_backward(float g, const float* diff, const float* scale, const float* mask, int64_t M,
                                 int64_t H, int64_t A, float* grad_v) {
  const float two_over_a = 2.0f / static_cast<float>(A);
  for (int64_t m = 0; m < M; ++m) {
    for (int64_t h = 0; h < H; ++h) {
      // d loss / d v = g weight_m mask_mh / max(sum mask, 1) (2 / A) (v - (a - eps)).
      const float f = g * scale[m] * mask[m * H + h] * two_over_a;
      const int64_t row = (m * H + h) * A;
      for (int64_t a = 0; a < A; ++a) grad_v[row + a] = f * diff[row + a];
    }
  }
}

}  // namespace pace

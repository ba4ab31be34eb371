#include "nn/adamw_kernel.h"

#include <cmath>

#include "nn/cpu_dispatch.h"
#include "nn/vector_math.h"

// Compiled with -fno-math-errno (src/nn/CMakeLists.txt) so that the square roots vectorise;
// nothing here reads errno.
namespace pace::nn {

namespace {
PACE_VECTOR_INLINE void adamw_update_body(float* p, const float* g, float* m, float* v, int64_t n,
                                          const AdamWStepScalars& s) {
  for (int64_t i = 0; i < n; ++i) {
    const float gi = g[i];
    const float mi = m[i] * s.beta1 + s.one_minus_beta1 * gi;
    const float vi = v[i] * s.beta2 + s.one_minus_beta2 * (gi * gi);
    m[i] = mi;
    v[i] = vi;
    const float denom = std::sqrt(vi) / s.sqrt_bias_correction2 + s.eps;
    p[i] = p[i] * s.decay + s.neg_step_size * (mi / denom);
  }
}
// Eight lanes instead of four for the square root and the two divisions, the same bits
// (PACE_AVX2: no contraction); about 1.7x on the default policy's parameters.
PACE_AVX2 void adamw_update_avx2(float* p, const float* g, float* m, float* v, int64_t n, const AdamWStepScalars& s) {
  adamw_update_body(p, g, m, v, n, s);
}
void adamw_update_baseline(float* p, const float* g, float* m, float* v, int64_t n, const AdamWStepScalars& s) {
  adamw_update_body(p, g, m, v, n, s);
}
}  // namespace

void adamw_update(float* p, const float* g, float* m, float* v, int64_t n, const AdamWStepScalars& s) {
  if (use_avx2_fma()) return adamw_update_avx2(p, g, m, v, n, s);
  adamw_update_baseline(p, g, m, v, n, s);
}

double sum_of_squares(const float* x, int64_t n) {
  // Four partial sums, so that the loop is not one long dependency chain.
  double a = 0.0, b = 0.0, c = 0.0, d = 0.0;
  int64_t i = 0;
  for (; i + 4 <= n; i += 4) {
    a += static_cast<double>(x[i]) * x[i];
    b += static_cast<double>(x[i + 1]) * x[i + 1];
    c += static_cast<double>(x[i + 2]) * x[i + 2];
    d += static_cast<double>(x[i + 3]) * x[i + 3];
  }
  for (; i < n; ++i) a += static_cast<double>(x[i]) * x[i];
  return (a + b) + (c + d);
}

void scale_in_place(float* x, int64_t n, float factor) {
  for (int64_t i = 0; i < n; ++i) x[i] *= factor;
}

}  // namespace pace::nn

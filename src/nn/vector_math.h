#pragma once
// Scalar float functions written so that a loop over them vectorises (arithmetic and selects,
// no calls, no branches): glibc's expf and erff are a call per element. Shared by the native
// kernels (window_attention_kernel.cpp, mlp_kernel.cpp), which are compiled with
// -fno-math-errno -fno-trapping-math (src/nn/CMakeLists.txt) so that the selects vectorise.
// Torch-free, header-only (inline).
#include <cmath>
#include <cstdint>
#include <cstring>

// Inlined into every loop that calls them, whatever the loop's target (mlp_kernel.cpp builds its
// loops for two instruction sets): a call inside a loop would stop it vectorising.
#if defined(__GNUC__)
#define PACE_VECTOR_INLINE inline __attribute__((always_inline))
#else
#define PACE_VECTOR_INLINE inline
#endif

namespace pace::nn {

// std::min and std::max, spelled out so that they inline into every target's loop too (the
// same comparisons: a NaN in the first argument is returned, as std's are).
PACE_VECTOR_INLINE float min_of(float a, float b) { return b < a ? b : a; }
PACE_VECTOR_INLINE float max_of(float a, float b) { return a < b ? b : a; }

// exp(x) for x <= 0 (a softmax's shifted scores, a Gaussian's exp(-x^2 / 2)). Cody-Waite
// reduction x = k ln2 + r, |r| <= ln2 / 2, and Cephes' degree-6 polynomial for exp(r) (about
// 1 ulp, as LibTorch's Sleef expf_u10); k is rounded with the 1.5 * 2^23 trick, and below
// -87.3 (where 2^k leaves the normal floats) the result is 0, as is exp(-inf). Inputs above 0
// are taken as 0 (callers never pass one; the clamp keeps 2^k's integer arithmetic in range).
// NaN gives 0: callers that can see NaN handle it before.
PACE_VECTOR_INLINE float exp_nonpositive(float x) {
  const float xc = min_of(max_of(x, -87.3f), 0.0f);
  const float k = (xc * 1.44269504088896341f + 12582912.0f) - 12582912.0f;  // round(x / ln2)
  const float r = (xc - k * 0.693359375f) - k * -2.12194440e-4f;            // ln2 in two parts
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  p = p * (r * r) + r + 1.0f;
  const int32_t bits = (static_cast<int32_t>(k) + 127) << 23;  // 2^k
  float scale;
  std::memcpy(&scale, &bits, sizeof(scale));
  return x >= -87.3f ? p * scale : 0.0f;  // 0 below, and for -inf
}

// GELU with the exact (erf) form, gelu(z) = z Phi(z) = z / 2 (1 + erf(z / sqrt 2)), and its
// derivative gelu'(z) = Phi(z) + z phi(z), phi(z) = exp(-z^2 / 2) / sqrt(2 pi), from one exp:
// erf by Abramowitz & Stegun 7.1.26 (|error| <= 1.5e-7, the formula of LibTorch's vectorised
// erf), erf(u) = 1 - t (a1 + t (a2 + t (a3 + t (a4 + t a5)))) exp(-u^2), t = 1 / (1 + p u),
// for u = |z| / sqrt 2 >= 0, so that exp(-u^2) = exp(-z^2 / 2) is phi's exponential too.
// Both errors are absolute, about 1e-7 of Phi: GELU's values and derivative are within float
// tolerance of LibTorch's (tested, tests/nn/test_fused_mlp.cpp), not bitwise the same.
struct GeluValue {
  float value;       // gelu(z)
  float derivative;  // gelu'(z)
};

PACE_VECTOR_INLINE GeluValue gelu_with_derivative(float z) {
  // z / sqrt 2 needs no clamp: beyond |u| = 9.35 exp_nonpositive gives 0 (u^2 = inf included),
  // so erf_abs is exactly 1 whatever t is. |u| and erf's sign are bit operations (fabs,
  // copysign), not selects: with selects GCC's vectorised loops computed t and poly twice.
  const float u = z * 0.70710678118654752f;
  const float au = std::fabs(u);
  const float t = 1.0f / (1.0f + 0.3275911f * au);
  float poly = 1.061405429f;
  poly = poly * t - 1.453152027f;
  poly = poly * t + 1.421413741f;
  poly = poly * t - 0.284496736f;
  poly = poly * t + 0.254829592f;
  const float gauss = exp_nonpositive(-(u * u));  // exp(-z^2 / 2)
  const float erf_abs = 1.0f - poly * t * gauss;
  const float erf = std::copysign(erf_abs, u);
  const float phi_cdf = 0.5f * (1.0f + erf);  // Phi(z)
  return {z * phi_cdf, phi_cdf + z * (0.39894228040143268f * gauss)};
}

}  // namespace pace::nn

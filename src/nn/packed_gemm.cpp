#include "nn/packed_gemm.h"

#include <algorithm>

#include "core/error.h"
#include "nn/cpu_dispatch.h"
#include "nn/mlp_kernel.h"

#if defined(__GNUC__) && defined(__x86_64__)
#include <immintrin.h>
#define PACE_PACKED_GEMM_AVX2 1
#endif

namespace pace::nn {

namespace {
constexpr int64_t kPanel = 16;  // outputs per packed panel: two 8-float registers
constexpr int64_t kRows = 6;    // rows per block: 6 x 2 accumulators, 2 panel loads, a broadcast

#ifdef PACE_PACKED_GEMM_AVX2
// Rows [0, R) of a block times one panel: acc[r] = sum_k x[r, k] panel[k, :], k in order, then
// y = alpha acc + beta y over the panel's `cols` outputs (16, or fewer in the last panel).
template <int R>
PACE_AVX2_FMA void panel_block(const float* x, int64_t ldx, const float* panel, int64_t k_len, float alpha, float beta,
                               float* y, int64_t ldy, int64_t cols) {
  // Every loop over r unrolled, so that the accumulators stay in registers.
  __m256 acc[R][2];
#pragma GCC unroll 6
  for (int r = 0; r < R; ++r) acc[r][0] = acc[r][1] = _mm256_setzero_ps();
  for (int64_t k = 0; k < k_len; ++k) {
    const __m256 b0 = _mm256_loadu_ps(panel + k * kPanel);
    const __m256 b1 = _mm256_loadu_ps(panel + k * kPanel + 8);
#pragma GCC unroll 6
    for (int r = 0; r < R; ++r) {
      const __m256 a = _mm256_broadcast_ss(x + r * ldx + k);
      acc[r][0] = _mm256_fmadd_ps(a, b0, acc[r][0]);
      acc[r][1] = _mm256_fmadd_ps(a, b1, acc[r][1]);
    }
  }
  const __m256 va = _mm256_set1_ps(alpha);
#pragma GCC unroll 6
  for (int r = 0; r < R; ++r) {
    float* yr = y + r * ldy;
    if (cols == kPanel) {
      __m256 v0 = _mm256_mul_ps(va, acc[r][0]), v1 = _mm256_mul_ps(va, acc[r][1]);
      if (beta != 0.0f) {
        v0 = _mm256_add_ps(v0, _mm256_loadu_ps(yr));
        v1 = _mm256_add_ps(v1, _mm256_loadu_ps(yr + 8));
      }
      _mm256_storeu_ps(yr, v0);
      _mm256_storeu_ps(yr + 8, v1);
    } else {
      alignas(32) float lanes[kPanel];
      _mm256_store_ps(lanes, acc[r][0]);
      _mm256_store_ps(lanes + 8, acc[r][1]);
      for (int64_t c = 0; c < cols; ++c) yr[c] = alpha * lanes[c] + (beta != 0.0f ? yr[c] : 0.0f);
    }
  }
}

PACE_AVX2_FMA void multiply_panels(const float* packed, int64_t in, int64_t out, const float* x, int64_t rows,
                                   int64_t ldx, float alpha, float beta, float* y, int64_t ldy) {
  for (int64_t p = 0; p * kPanel < out; ++p) {
    // The panel (in x 16 floats) stays in L1 while every block of rows passes over it.
    const float* panel = packed + p * in * kPanel;
    const int64_t cols = std::min(kPanel, out - p * kPanel);
    for (int64_t r = 0; r < rows; r += kRows) {
      const float* xr = x + r * ldx;
      float* yr = y + r * ldy + p * kPanel;
      switch (std::min(kRows, rows - r)) {
        case 1: panel_block<1>(xr, ldx, panel, in, alpha, beta, yr, ldy, cols); break;
        case 2: panel_block<2>(xr, ldx, panel, in, alpha, beta, yr, ldy, cols); break;
        case 3: panel_block<3>(xr, ldx, panel, in, alpha, beta, yr, ldy, cols); break;
        case 4: panel_block<4>(xr, ldx, panel, in, alpha, beta, yr, ldy, cols); break;
        case 5: panel_block<5>(xr, ldx, panel, in, alpha, beta, yr, ldy, cols); break;
        default: panel_block<6>(xr, ldx, panel, in, alpha, beta, yr, ldy, cols); break;
      }
    }
  }
}
#endif
}  // namespace

void PackedWeight::pack(const float* weight, int64_t out, int64_t in, int64_t ld) {
  if (out <= 0 || in <= 0 || ld < in) throw Error("packed weight: out and in must be positive, the stride at least in");
  in_ = in;
  out_ = out;
  panels_ = false;
#ifdef PACE_PACKED_GEMM_AVX2
  panels_ = use_avx2_fma();
#endif
  if (!panels_) {
    packed_.resize(static_cast<size_t>(out * in));
    for (int64_t o = 0; o < out; ++o) std::copy(weight + o * ld, weight + o * ld + in, packed_.data() + o * in);
    return;
  }
  const int64_t panels = (out + kPanel - 1) / kPanel;
  packed_.assign(static_cast<size_t>(panels * in * kPanel), 0.0f);  // the last panel's padding: 0
  // Panel by panel, its 16 rows of the weight read side by side and written in order.
  for (int64_t p = 0; p < panels; ++p) {
    float* panel = packed_.data() + p * in * kPanel;
    const int64_t cols = std::min(kPanel, out - p * kPanel);
    for (int64_t k = 0; k < in; ++k)
      for (int64_t j = 0; j < cols; ++j) panel[k * kPanel + j] = weight[(p * kPanel + j) * ld + k];
  }
}

void PackedWeight::multiply(const float* x, int64_t rows, int64_t ldx, float alpha, float beta, float* y,
                            int64_t ldy) const {
  if (beta != 0.0f && beta != 1.0f) throw Error("packed weight: beta must be 0 or 1");
  if (rows <= 0) return;
#ifdef PACE_PACKED_GEMM_AVX2
  if (panels_) return multiply_panels(packed_.data(), in_, out_, x, rows, ldx, alpha, beta, y, ldy);
#endif
  sgemm(false, true, rows, out_, in_, alpha, x, ldx, packed_.data(), in_, beta, y, ldy);
}

}  // namespace pace::nn

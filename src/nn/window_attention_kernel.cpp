#include "nn/window_attention_kernel.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "core/error.h"
#include "nn/cpu_dispatch.h"
#include "nn/vector_math.h"

// Compiled with -fno-math-errno -fno-trapping-math (src/nn/CMakeLists.txt): nothing here reads
// errno or the floating-point exception flags, and the selects below then vectorise.
//
// Loop shapes, for a compiler that keeps float sums in order (no -ffast-math): the inner loops
// that carry the FLOPs run over independent outputs, not a reduction, so that they vectorise
// (the softmax's max and sum over a row's W keys stay scalar reductions). Scores and
// dP are computed four keys at a time, each block's sums over the head's features e (in
// order) held in one register, from the keys (values) transposed to [d][W'] (W' = W rounded
// up to 4, padded with zeros); the context and the gradients sum over keys j (in order) with
// the d partial results side by side. D, the head width, is a template argument for the
// common widths (the default is 16), 0 for any other width.
namespace pace::nn {

namespace {
const float* token(const TokenArray& a, int64_t n, int64_t t) {
  return a.data + n * a.window_stride + t * a.token_stride;
}

int64_t round_up4(int64_t n) { return (n + 3) / 4 * 4; }

// Copies head h of every token of one window, transposed: out[e * Wp + j] = a(n, j)[h d + e],
// zeros for j in [W, Wp).
void transpose_head(const TokenArray& a, int64_t n, int64_t W, int64_t Wp, int64_t h, int64_t d, float* out) {
  std::fill(out, out + d * Wp, 0.0f);
  for (int64_t j = 0; j < W; ++j) {
    const float* aj = token(a, n, j) + h * d;
    for (int64_t e = 0; e < d; ++e) out[e * Wp + j] = aj[e];
  }
}

// kNative: window_attention_forward_native's variant (window_attention_kernel.h): eight keys
// at a time and the scores padded to a multiple of 8 with -inf, the softmax's max and sum over
// them in eight lanes (the max is the same number; the sum is added in another order), for a
// build with AVX2 and FMA. Otherwise the reference's loops, unchanged.
template <int D, bool kNative>
PACE_VECTOR_INLINE void forward_body(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                                     const WindowAttentionShape& shape, float* probs, float* context) {
  constexpr int kKeys = kNative ? 8 : 4;  // keys per block of scores
  const int64_t N = shape.windows, Q = shape.queries, W = shape.keys, H = shape.heads;
  const int64_t d = D > 0 ? D : shape.head_dim, F = H * d, Wp = (W + kKeys - 1) / kKeys * kKeys;
  std::vector<float> keys_t(static_cast<size_t>(d * Wp)), scores(static_cast<size_t>(Wp));
  std::vector<float> acc_store(static_cast<size_t>(d));
  const float minus_inf = -std::numeric_limits<float>::infinity();
  for (int64_t n = 0; n < N; ++n) {
    const bool* pad = padding ? padding + n * W : nullptr;
    for (int64_t h = 0; h < H; ++h) {
      transpose_head(k, n, W, Wp, h, d, keys_t.data());
      for (int64_t i = 0; i < Q; ++i) {
        const float* qi = token(q, n, i) + h * d;
        float* s = scores.data();
        // s_j = sum_e q_e k_je, e in order, kKeys keys at a time in registers.
        for (int64_t j0 = 0; j0 < Wp; j0 += kKeys) {
          float acc[kKeys] = {};
          for (int64_t e = 0; e < d; ++e) {
            const float qe = qi[e];
            const float* kt = keys_t.data() + e * Wp + j0;
            for (int jj = 0; jj < kKeys; ++jj) acc[jj] += qe * kt[jj];
          }
          for (int jj = 0; jj < kKeys; ++jj) s[j0 + jj] = acc[jj];
        }
        // softmax over the keys that are not padding, as exp(s - max) / sum.
        if (pad) {
          for (int64_t j = 0; j < W; ++j) s[j] = pad[j] ? minus_inf : s[j];
        }
        // The largest score (std::max skips NaN), and whether any score is NaN (an integer OR,
        // which vectorises).
        float top = minus_inf;
        float lanes[kKeys];
        if (kNative) {
          for (int64_t j = W; j < Wp; ++j) s[j] = minus_inf;  // the last block's tail: exp gives 0
          for (int jj = 0; jj < kKeys; ++jj) lanes[jj] = minus_inf;
          for (int64_t j0 = 0; j0 < Wp; j0 += kKeys)
            for (int jj = 0; jj < kKeys; ++jj) lanes[jj] = max_of(lanes[jj], s[j0 + jj]);
          for (int jj = 0; jj < kKeys; ++jj) top = max_of(top, lanes[jj]);
        } else {
          for (int64_t j = 0; j < W; ++j) top = std::max(top, s[j]);
        }
        int nan_scores = 0;
        for (int64_t j = 0; j < W; ++j) nan_scores |= s[j] != s[j];
        const bool nan_row = nan_scores || top == minus_inf;
        if (nan_row) top = 0.0f;  // computed through, then overwritten below
        float sum = 0.0f;
        if (kNative) {
          for (int64_t j = 0; j < Wp; ++j) s[j] = exp_nonpositive(s[j] - top);
          for (int jj = 0; jj < kKeys; ++jj) lanes[jj] = 0.0f;
          for (int64_t j0 = 0; j0 < Wp; j0 += kKeys)
            for (int jj = 0; jj < kKeys; ++jj) lanes[jj] += s[j0 + jj];
          sum = ((lanes[0] + lanes[kKeys / 2]) + (lanes[1] + lanes[kKeys / 2 + 1])) +
                ((lanes[2] + lanes[kKeys / 2 + 2]) + (lanes[3] + lanes[kKeys / 2 + 3]));
        } else {
          for (int64_t j = 0; j < W; ++j) s[j] = exp_nonpositive(s[j] - top);  // exp(-inf) = 0: padding
          for (int64_t j = 0; j < W; ++j) sum += s[j];
        }
        const float inv = 1.0f / sum;
        for (int64_t j = 0; j < W; ++j) s[j] *= inv;
        if (probs) std::copy(s, s + W, probs + ((n * H + h) * Q + i) * W);
        // c_e = sum_j p_j v_je, j in order; the d sums side by side.
        float acc_fixed[D > 0 ? D : 1];
        float* acc = D > 0 ? acc_fixed : acc_store.data();
        for (int64_t e = 0; e < d; ++e) acc[e] = 0.0f;
        for (int64_t j = 0; j < W; ++j) {
          const float pj = s[j];
          const float* vj = token(v, n, j) + h * d;
          for (int64_t e = 0; e < d; ++e) acc[e] += pj * vj[e];
        }
        float* c_out = context + (n * Q + i) * F + h * d;
        std::copy(acc, acc + d, c_out);
        if (nan_row) {
          // Every key padding (top = -inf) or a NaN score: the row's softmax and context are
          // NaN, as LibTorch's softmax of an all -inf or a NaN-holding row gives.
          const float nan = std::numeric_limits<float>::quiet_NaN();
          if (probs) std::fill(probs + ((n * H + h) * Q + i) * W, probs + ((n * H + h) * Q + i + 1) * W, nan);
          std::fill(c_out, c_out + d, nan);
        }
      }
    }
  }
}

template <int D>
void forward_impl(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                  const WindowAttentionShape& shape, float* probs, float* context) {
  forward_body<D, false>(q, k, v, padding, shape, probs, context);
}

template <int D>
PACE_AVX2_FMA void forward_native_avx2(const TokenArray& q, const TokenArray& k, const TokenArray& v,
                                       const bool* padding, const WindowAttentionShape& shape, float* probs,
                                       float* context) {
  forward_body<D, true>(q, k, v, padding, shape, probs, context);
}

template <int D>
void forward_native_baseline(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                             const WindowAttentionShape& shape, float* probs, float* context) {
  forward_body<D, true>(q, k, v, padding, shape, probs, context);
}

template <int D>
void forward_native(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                    const WindowAttentionShape& shape, float* probs, float* context) {
  if (use_avx2_fma()) return forward_native_avx2<D>(q, k, v, padding, shape, probs, context);
  forward_native_baseline<D>(q, k, v, padding, shape, probs, context);
}

template <int D>
void backward_impl(const TokenArray& q, const TokenArray& k, const TokenArray& v, const float* probs,
                   const float* grad_context, const WindowAttentionShape& shape, float* grad_q, float* grad_k,
                   float* grad_v) {
  const int64_t N = shape.windows, Q = shape.queries, W = shape.keys, H = shape.heads;
  const int64_t d = D > 0 ? D : shape.head_dim, F = H * d, Wp = round_up4(W);
  std::fill(grad_k, grad_k + N * W * F, 0.0f);
  std::fill(grad_v, grad_v + N * W * F, 0.0f);
  std::vector<float> values_t(static_cast<size_t>(d * Wp)), dp(static_cast<size_t>(Wp));
  std::vector<float> acc_store(static_cast<size_t>(d));
  for (int64_t n = 0; n < N; ++n) {
    for (int64_t h = 0; h < H; ++h) {
      transpose_head(v, n, W, Wp, h, d, values_t.data());
      for (int64_t i = 0; i < Q; ++i) {
        const float* P = probs + ((n * H + h) * Q + i) * W;
        const float* dc = grad_context + (n * Q + i) * F + h * d;
        const float* qi = token(q, n, i) + h * d;
        // dP_ij = dC_i . V_j (over e, in order, the keys side by side).
        for (int64_t j0 = 0; j0 < Wp; j0 += 4) {
          float acc4[4] = {0.0f, 0.0f, 0.0f, 0.0f};
          for (int64_t e = 0; e < d; ++e) {
            const float g = dc[e];
            const float* vt = values_t.data() + e * Wp + j0;
            for (int jj = 0; jj < 4; ++jj) acc4[jj] += g * vt[jj];
          }
          for (int jj = 0; jj < 4; ++jj) dp[static_cast<size_t>(j0 + jj)] = acc4[jj];
        }
        float row = 0.0f;
        for (int64_t j = 0; j < W; ++j) row += P[j] * dp[static_cast<size_t>(j)];
        // Softmax backward dS_ij = P_ij (dP_ij - sum_j' P_ij' dP_ij'); then dQ_i = sum_j dS_ij K_j,
        // dK_j += dS_ij Q_i and dV_j += P_ij dC_i.
        float acc_fixed[D > 0 ? D : 1];
        float* acc = D > 0 ? acc_fixed : acc_store.data();
        for (int64_t e = 0; e < d; ++e) acc[e] = 0.0f;
        for (int64_t j = 0; j < W; ++j) {
          const float pj = P[j];
          const float s = pj * (dp[static_cast<size_t>(j)] - row);
          const float* kj = token(k, n, j) + h * d;
          float* gk = grad_k + (n * W + j) * F + h * d;
          float* gv = grad_v + (n * W + j) * F + h * d;
          for (int64_t e = 0; e < d; ++e) {
            acc[e] += s * kj[e];
            gk[e] += s * qi[e];
            gv[e] += pj * dc[e];
          }
        }
        std::copy(acc, acc + d, grad_q + (n * Q + i) * F + h * d);
      }
    }
  }
}
}  // namespace

namespace {
// Windows whose features are computed (TokenArray) are formed this many at a time into buffers
// that stay in L2 (32 windows of 17 tokens of q, k and v at 64 features: 418 KB), and the loops
// above run on those; stored windows go to the loops as they are.
constexpr int64_t kFormedWindows = 32;

bool stored(const TokenArray& a) { return !a.computed() && a.windows_per_group <= 0; }

// A stored array as forward_impl and backward_impl read it: window n at data + n * window_stride.
TokenArray plain(const TokenArray& a) { return {a.data + a.first * a.window_stride, a.window_stride, a.token_stride}; }

const float* window_base(const TokenArray& a, int64_t n) {
  const int64_t m = a.first + n;
  if (a.windows_per_group <= 0) return a.data + m * a.window_stride;
  return a.data + (m / a.windows_per_group) * a.group_stride + (m % a.windows_per_group) * a.window_stride;
}

// Windows [first, first + count) of `a`, `tokens` rows of F features each, into `out` as
// TokenArray describes: (stored + position) * scale, one rounding per operation.
void form_windows(const TokenArray& a, int64_t first, int64_t count, int64_t tokens, int64_t F, float* out) {
  for (int64_t n = 0; n < count; ++n) {
    const float* base = window_base(a, first + n);
    for (int64_t t = 0; t < tokens; ++t) {
      const float* x = base + t * a.token_stride;
      float* y = out + (n * tokens + t) * F;
      if (a.position) {
        const float* p = a.position + t * a.position_stride;
        if (a.scale != 1.0f) {
          for (int64_t f = 0; f < F; ++f) y[f] = (x[f] + p[f]) * a.scale;
        } else {
          for (int64_t f = 0; f < F; ++f) y[f] = x[f] + p[f];
        }
      } else {
        for (int64_t f = 0; f < F; ++f) y[f] = x[f] * a.scale;
      }
    }
  }
}

void forward_stored(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                    const WindowAttentionShape& shape, float* probs, float* context, bool native) {
  switch (shape.head_dim) {
    case 8:
      return (native ? forward_native<8> : forward_impl<8>)(q, k, v, padding, shape, probs, context);
    case 16:
      return (native ? forward_native<16> : forward_impl<16>)(q, k, v, padding, shape, probs, context);
    case 32:
      return (native ? forward_native<32> : forward_impl<32>)(q, k, v, padding, shape, probs, context);
    default:
      return (native ? forward_native<0> : forward_impl<0>)(q, k, v, padding, shape, probs, context);
  }
}

void forward_any(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                 const WindowAttentionShape& shape, float* probs, float* context, bool native) {
  if (stored(q) && stored(k) && stored(v))
    return forward_stored(plain(q), plain(k), plain(v), padding, shape, probs, context, native);
  const int64_t N = shape.windows, Q = shape.queries, W = shape.keys, H = shape.heads, F = H * shape.head_dim;
  const int64_t block = std::min(N, kFormedWindows);
  std::vector<float> q_formed(static_cast<size_t>(block * Q * F)), k_formed(static_cast<size_t>(block * W * F));
  std::vector<float> v_formed(static_cast<size_t>(block * W * F));
  for (int64_t first = 0; first < N; first += block) {
    const int64_t count = std::min(block, N - first);
    form_windows(q, first, count, Q, F, q_formed.data());
    form_windows(k, first, count, W, F, k_formed.data());
    form_windows(v, first, count, W, F, v_formed.data());
    WindowAttentionShape part = shape;
    part.windows = count;
    forward_stored({q_formed.data(), Q * F, F}, {k_formed.data(), W * F, F}, {v_formed.data(), W * F, F},
                   padding ? padding + first * W : nullptr, part, probs ? probs + first * H * Q * W : nullptr,
                   context + first * Q * F, native);
  }
}
}  // namespace

void window_attention_forward(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                              const WindowAttentionShape& shape, float* probs, float* context) {
  forward_any(q, k, v, padding, shape, probs, context, /*native=*/false);
}

void window_attention_forward_native(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                                     const WindowAttentionShape& shape, float* probs, float* context) {
  forward_any(q, k, v, padding, shape, probs, context, /*native=*/true);
}

void window_attention_backward(const TokenArray& q, const TokenArray& k, const TokenArray& v, const float* probs,
                               const float* grad_context, const WindowAttentionShape& shape, float* grad_q,
                               float* grad_k, float* grad_v) {
  if (!stored(q) || !stored(k) || !stored(v)) throw Error("window attention's backward reads stored windows only");
  switch (shape.head_dim) {
    case 8:
      return backward_impl<8>(plain(q), plain(k), plain(v), probs, grad_context, shape, grad_q, grad_k, grad_v);
    case 16:
      return backward_impl<16>(plain(q), plain(k), plain(v), probs, grad_context, shape, grad_q, grad_k, grad_v);
    case 32:
      return backward_impl<32>(plain(q), plain(k), plain(v), probs, grad_context, shape, grad_q, grad_k, grad_v);
    default:
      return backward_impl<0>(plain(q), plain(k), plain(v), probs, grad_context, shape, grad_q, grad_k, grad_v);
  }
}

}  // namespace pace::nn

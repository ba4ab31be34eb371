#include "nn/temporal_encoder_kernel.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "core/error.h"
#include "nn/cpu_dispatch.h"
#include "nn/mlp_kernel.h"
#include "nn/vector_math.h"
#include "nn/window_attention_kernel.h"

// Compiled with -fno-math-errno -fno-trapping-math (src/nn/CMakeLists.txt), as the other native
// kernels, so that the selects vectorise. The reductions (a LayerNorm row's mean and variance, a
// score's dot product) are summed in eight lanes side by side and the lanes then pairwise: an
// order fixed by the code, so the bits depend on the inputs only, and one the compiler keeps as
// vector adds without -ffast-math.
namespace pace::nn {

namespace {

// Windows that go through the whole stack of layers together: 32 windows of 17 tokens are 544
// rows, whose activations (544 x 64 floats, 139 KB; the feed-forward's 544 x 128, 278 KB) stay
// in a core's L2 from one GEMM or pass to the next, and 544 rows still keep OpenBLAS's GEMM
// kernels at their rate. (Chosen by that arithmetic; other sizes were not measured.)
constexpr int64_t kBlockWindows = 32;

using Buffer = std::unique_ptr<float[]>;
Buffer buffer(int64_t n) { return Buffer(new float[static_cast<size_t>(std::max<int64_t>(n, 1))]); }

// Sum of v[0, n) in eight lanes (element i in lane i % 8), the lanes added pairwise, then the tail.
PACE_VECTOR_INLINE float lane_sum(const float* v, int64_t n) {
  float acc[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
  int64_t i = 0;
  for (; i + 8 <= n; i += 8)
    for (int e = 0; e < 8; ++e) acc[e] += v[i + e];
  float tail = 0.0f;
  for (; i < n; ++i) tail += v[i];
  return (((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))) + tail;
}

// sum_i (v_i - mean)^2 in the same lanes.
PACE_VECTOR_INLINE float lane_squares(const float* v, int64_t n, float mean) {
  float acc[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
  int64_t i = 0;
  for (; i + 8 <= n; i += 8)
    for (int e = 0; e < 8; ++e) {
      const float c = v[i + e] - mean;
      acc[e] += c * c;
    }
  float tail = 0.0f;
  for (; i < n; ++i) tail += (v[i] - mean) * (v[i] - mean);
  return (((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))) + tail;
}

// a . b over n in the same lanes.
PACE_VECTOR_INLINE float lane_dot(const float* a, const float* b, int64_t n) {
  float acc[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
  int64_t i = 0;
  for (; i + 8 <= n; i += 8)
    for (int e = 0; e < 8; ++e) acc[e] += a[i + e] * b[i + e];
  float tail = 0.0f;
  for (; i < n; ++i) tail += a[i] * b[i];
  return (((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))) + tail;
}

// One pass per row: the residual sum in LibTorch's order ((a + b) + (z + bias): the residual,
// then the Linear's output with its bias, as addmm gives it), then LayerNorm with the biased
// variance, y = (v - mean) / sqrt(var + eps) gamma + beta.
PACE_VECTOR_INLINE void residual_layer_norm_body(const float* a, int64_t lda, const float* b, int64_t ldb, float* z,
                                                 int64_t ldz, int64_t rows, int64_t F, const float* bias,
                                                 const float* gamma, const float* beta, float eps) {
  const float inv_f = 1.0f / static_cast<float>(F);
  for (int64_t i = 0; i < rows; ++i) {
    const float* ar = a + i * lda;
    float* zr = z + i * ldz;
    if (b && bias) {
      const float* br = b + i * ldb;
      for (int64_t f = 0; f < F; ++f) zr[f] = (ar[f] + br[f]) + (zr[f] + bias[f]);
    } else if (b) {
      const float* br = b + i * ldb;
      for (int64_t f = 0; f < F; ++f) zr[f] = (ar[f] + br[f]) + zr[f];
    } else if (bias) {
      for (int64_t f = 0; f < F; ++f) zr[f] = ar[f] + (zr[f] + bias[f]);
    } else {
      for (int64_t f = 0; f < F; ++f) zr[f] = ar[f] + zr[f];
    }
    const float mean = lane_sum(zr, F) * inv_f;
    const float var = lane_squares(zr, F, mean) * inv_f;
    const float rstd = 1.0f / std::sqrt(var + eps);
    for (int64_t f = 0; f < F; ++f) zr[f] = (zr[f] - mean) * rstd * gamma[f] + beta[f];
  }
}

PACE_AVX2_FMA void residual_layer_norm_avx2(const float* a, int64_t lda, const float* b, int64_t ldb, float* z,
                                            int64_t ldz, int64_t rows, int64_t F, const float* bias, const float* gamma,
                                            const float* beta, float eps) {
  residual_layer_norm_body(a, lda, b, ldb, z, ldz, rows, F, bias, gamma, beta, eps);
}
void residual_layer_norm_baseline(const float* a, int64_t lda, const float* b, int64_t ldb, float* z, int64_t ldz,
                                  int64_t rows, int64_t F, const float* bias, const float* gamma, const float* beta,
                                  float eps) {
  residual_layer_norm_body(a, lda, b, ldb, z, ldz, rows, F, bias, gamma, beta, eps);
}

// The last layer's attention for `count` windows by associativity (the header's formula):
// x [count, W, F] the tokens, qk [count, H, F] the centres' s q^h W_k^h, padding [count, W];
// mixed [count, H, F] gets sum_j p^h_j x_j. p: scratch of H * W floats. The softmax is the one
// of window_attention_kernel.cpp: exp(s - max) / sum over the keys that are not padding.
PACE_VECTOR_INLINE void centre_attention_body(const float* x, const float* qk, const bool* padding, int64_t count,
                                              int64_t W, int64_t H, int64_t F, float* p, float* mixed) {
  const float minus_inf = -std::numeric_limits<float>::infinity();
  for (int64_t m = 0; m < count; ++m) {
    const float* xm = x + m * W * F;
    const bool* pad = padding + m * W;
    for (int64_t h = 0; h < H; ++h) {
      const float* q = qk + (m * H + h) * F;
      float* ph = p + h * W;
      for (int64_t j = 0; j < W; ++j) ph[j] = pad[j] ? minus_inf : lane_dot(q, xm + j * F, F);
      float top = minus_inf;
      for (int64_t j = 0; j < W; ++j) top = max_of(top, ph[j]);
      // All keys padding: exp gives 0 everywhere, the sum 0 and the row NaN (LibTorch's softmax).
      if (top == minus_inf) top = 0.0f;
      for (int64_t j = 0; j < W; ++j) ph[j] = exp_nonpositive(ph[j] - top);
      float sum = 0.0f;
      for (int64_t j = 0; j < W; ++j) sum += ph[j];
      const float inv = 1.0f / sum;
      for (int64_t j = 0; j < W; ++j) ph[j] = sum > 0.0f ? ph[j] * inv : std::numeric_limits<float>::quiet_NaN();
    }
    float* mm = mixed + m * H * F;
    std::fill(mm, mm + H * F, 0.0f);
    for (int64_t j = 0; j < W; ++j) {  // j in order for every output
      const float* xj = xm + j * F;
      for (int64_t h = 0; h < H; ++h) {
        const float pj = p[h * W + j];
        float* out = mm + h * F;
        for (int64_t f = 0; f < F; ++f) out[f] += pj * xj[f];
      }
    }
  }
}

PACE_AVX2_FMA void centre_attention_avx2(const float* x, const float* qk, const bool* padding, int64_t count, int64_t W,
                                         int64_t H, int64_t F, float* p, float* mixed) {
  centre_attention_body(x, qk, padding, count, W, H, F, p, mixed);
}
void centre_attention_baseline(const float* x, const float* qk, const bool* padding, int64_t count, int64_t W,
                               int64_t H, int64_t F, float* p, float* mixed) {
  centre_attention_body(x, qk, padding, count, W, H, F, p, mixed);
}

void centre_attention(const float* x, const float* qk, const bool* padding, int64_t count, int64_t W, int64_t H,
                      int64_t F, float* p, float* mixed) {
  if (use_avx2_fma()) return centre_attention_avx2(x, qk, padding, count, W, H, F, p, mixed);
  centre_attention_baseline(x, qk, padding, count, W, H, F, p, mixed);
}

// y = x W^T for x [rows, in] (row stride ldx) and W [out, in]: into y [rows, out] contiguous.
void linear_no_bias(const float* x, int64_t ldx, int64_t rows, const float* weight, int64_t in, int64_t out, float* y) {
  sgemm(false, true, rows, out, in, 1.0f, x, ldx, weight, in, 0.0f, y, out);
}

// Scratch for one block of windows, sized once per call.
struct Workspace {
  int64_t rows = 0;  // kBlockWindows * W
  Buffer tokens, other, attended, hidden, qkv;
  Buffer query, query_keys, mixed, probs;
};

class Encoder {
 public:
  Encoder(const TemporalWindows& w, const std::vector<EncoderLayerWeights>& layers, const TemporalEncoderShape& s)
      : w_(w), layers_(layers), F_(s.features), H_(s.heads), d_(s.features / s.heads), W_(2 * w.radius + 1) {
    scale_ = static_cast<float>(1.0 / std::sqrt(static_cast<double>(d_)));  // as MultiheadAttention scales q
    int64_t ff = 0;
    for (const auto& l : layers_) ff = std::max(ff, l.feed_forward);
    const int64_t block = std::min(kBlockWindows, w_.windows);
    ws_.rows = block * W_;
    ws_.tokens = buffer(ws_.rows * F_);
    ws_.other = buffer(ws_.rows * F_);
    ws_.attended = buffer(ws_.rows * F_);
    ws_.hidden = buffer(ws_.rows * ff);
    if (layers_.size() > 2) ws_.qkv = buffer(ws_.rows * 3 * F_);
    ws_.query = buffer(block * F_);
    ws_.query_keys = buffer(block * H_ * F_);
    ws_.mixed = buffer(block * H_ * F_);
    ws_.probs = buffer(H_ * W_);
    project_first_layer();
    if (layers_.size() > 1) fold_value_bias();
  }

  void run(float* out) {
    for (int64_t m0 = 0; m0 < w_.windows; m0 += kBlockWindows) {
      const int64_t count = std::min(kBlockWindows, w_.windows - m0);
      const bool single = layers_.size() == 1;
      // The first layer's output: every token, or the centre's straight into out.
      first_layer(m0, count, single ? out + m0 * F_ : ws_.tokens.get());
      if (single) continue;
      float* x = ws_.tokens.get();
      float* spare = ws_.other.get();
      for (size_t l = 1; l + 1 < layers_.size(); ++l) {
        middle_layer(layers_[l], m0, count, x, spare);
        std::swap(x, spare);
      }
      last_layer(layers_.back(), m0, count, x, out + m0 * F_);
    }
  }

 private:
  const float* frame(int64_t m, int64_t t) const {
    return w_.frames + w_.chunk[m] * w_.chunk_stride + (w_.first[m] + t) * F_;
  }

  // The first layer's in-projection without its bias once per frame of every chunk, [chunks,
  // chunk_frames, 3F], and with it once per position, [W, 3F]: token j of a window is the
  // sum of its frame's row and row j (formed by the attention kernel, as LibTorch adds them).
  void project_first_layer() {
    const EncoderLayerWeights& l = layers_.front();
    const int64_t three_f = 3 * F_;
    per_frame_ = buffer(w_.chunks * w_.chunk_frames * three_f);
    for (int64_t c = 0; c < w_.chunks; ++c)
      linear_no_bias(w_.frames + c * w_.chunk_stride, F_, w_.chunk_frames, l.in_proj_weight, F_, three_f,
                     per_frame_.get() + c * w_.chunk_frames * three_f);
    per_position_ = buffer(W_ * three_f);
    for (int64_t j = 0; j < W_; ++j)
      std::copy(l.in_proj_bias, l.in_proj_bias + three_f, per_position_.get() + j * three_f);
    sgemm(false, true, W_, three_f, F_, 1.0f, w_.positions, F_, l.in_proj_weight, F_, 1.0f, per_position_.get(),
          three_f);
  }

  // b_o + W_o b_v of the last layer: its values' bias, carried through the out-projection.
  void fold_value_bias() {
    const EncoderLayerWeights& l = layers_.back();
    const float* b_v = l.in_proj_bias + 2 * F_;
    folded_bias_.assign(static_cast<size_t>(F_), 0.0f);
    for (int64_t i = 0; i < F_; ++i) {
      folded_bias_[static_cast<size_t>(i)] = lane_dot(l.out_proj_weight + i * F_, b_v, F_) + l.out_proj_bias[i];
    }
  }

  // The first layer's attention context for windows [m0, m0 + count), into context [count, Q,
  // F], Q = W (every token queries) or 1 (query_token alone): nn::window_attention_forward over
  // each run of windows that are consecutive in one chunk, their tokens formed from the two
  // projections in the kernel's cache-sized buffers.
  void first_layer_context(int64_t m0, int64_t count, int64_t query_token, float* context) const {
    const int64_t three_f = 3 * F_, Q = query_token < 0 ? W_ : 1;
    int64_t m = m0;
    while (m < m0 + count) {
      int64_t n = 1;
      while (m + n < m0 + count && w_.chunk[m + n] == w_.chunk[m] && w_.first[m + n] == w_.first[m] + n) ++n;
      const float* base = per_frame_.get() + (w_.chunk[m] * w_.chunk_frames + w_.first[m]) * three_f;
      auto array = [&](int64_t part, int64_t token, float scale) {
        TokenArray a;
        a.data = base + part * F_ + token * three_f;
        a.window_stride = three_f;  // the next window starts one frame later
        a.token_stride = three_f;
        a.position = per_position_.get() + part * F_ + token * three_f;
        a.position_stride = three_f;
        a.scale = scale;
        return a;
      };
      const WindowAttentionShape shape{n, Q, W_, H_, d_};
      window_attention_forward_native(array(0, std::max<int64_t>(query_token, 0), scale_), array(1, 0, 1.0f),
                                      array(2, 0, 1.0f), w_.padding + m * W_, shape, nullptr,
                                      context + (m - m0) * Q * F_);
      m += n;
    }
  }

  // The feed-forward half of a layer over `rows` rows: y (the first LayerNorm's output) in
  // place of nothing; out <- LayerNorm(y + linear2(gelu(linear1(y)))).
  void feed_forward(const EncoderLayerWeights& l, const float* y, int64_t rows, float* out) {
    const int64_t ff = l.feed_forward;
    float* hidden = ws_.hidden.get();
    linear_no_bias(y, F_, rows, l.linear1_weight, F_, ff, hidden);
    bias_gelu(hidden, rows, ff, ff, l.linear1_bias, nullptr);
    linear_no_bias(hidden, ff, rows, l.linear2_weight, ff, F_, out);
    residual_layer_norm(y, F_, nullptr, 0, out, F_, rows, F_, l.linear2_bias, l.norm2_weight, l.norm2_bias,
                        l.norm2_eps);
  }

  void first_layer(int64_t m0, int64_t count, float* out) {
    const EncoderLayerWeights& l = layers_.front();
    const bool centre_only = layers_.size() == 1;
    const int64_t Q = centre_only ? 1 : W_, t0 = centre_only ? w_.radius : 0;
    float* context = ws_.other.get();
    float* attended = ws_.attended.get();
    first_layer_context(m0, count, centre_only ? w_.radius : -1, context);
    linear_no_bias(context, F_, count * Q, l.out_proj_weight, F_, F_, attended);
    // norm1(x + attn), x = frame + position, window by window (each a run of Q frame rows).
    for (int64_t i = 0; i < count; ++i) {
      residual_layer_norm(frame(m0 + i, t0), F_, w_.positions + t0 * F_, F_, attended + i * Q * F_, F_, Q, F_,
                          l.out_proj_bias, l.norm1_weight, l.norm1_bias, l.norm1_eps);
    }
    feed_forward(l, attended, count * Q, out);
  }

  // A layer between the first and the last: every token, over stored tokens x [count W, F].
  void middle_layer(const EncoderLayerWeights& l, int64_t m0, int64_t count, const float* x, float* out) {
    const int64_t rows = count * W_, three_f = 3 * F_;
    float* qkv = ws_.qkv.get();
    linear_no_bias(x, F_, rows, l.in_proj_weight, F_, three_f, qkv);
    add_bias(qkv, rows, three_f, three_f, l.in_proj_bias);
    const TokenArray q{qkv, W_ * three_f, three_f, 0, 0, 0, nullptr, 0, scale_};
    const TokenArray k{qkv + F_, W_ * three_f, three_f}, v{qkv + 2 * F_, W_ * three_f, three_f};
    float* context = out;  // free until the feed-forward writes it
    window_attention_forward_native(q, k, v, w_.padding + m0 * W_, {count, W_, W_, H_, d_}, nullptr, context);
    float* attended = ws_.attended.get();
    linear_no_bias(context, F_, rows, l.out_proj_weight, F_, F_, attended);
    residual_layer_norm(x, F_, nullptr, 0, attended, F_, rows, F_, l.out_proj_bias, l.norm1_weight, l.norm1_bias,
                        l.norm1_eps);
    feed_forward(l, attended, rows, out);
  }

  // The last layer, for the centre tokens alone, by associativity (the header's formula).
  void last_layer(const EncoderLayerWeights& l, int64_t m0, int64_t count, const float* x, float* out) {
    const float* centre = x + w_.radius * F_;  // row m at centre + m W F
    float* q = ws_.query.get();
    float* query_keys = ws_.query_keys.get();
    float* mixed = ws_.mixed.get();
    linear_no_bias(centre, W_ * F_, count, l.in_proj_weight, F_, F_, q);
    add_bias(q, count, F_, F_, l.in_proj_bias);
    const float* w_k = l.in_proj_weight + F_ * F_;
    const float* w_v = l.in_proj_weight + 2 * F_ * F_;
    for (int64_t h = 0; h < H_; ++h) {  // s q^h W_k^h: [count, d] x [d, F]
      sgemm(false, false, count, F_, d_, scale_, q + h * d_, F_, w_k + h * d_ * F_, F_, 0.0f, query_keys + h * F_,
            H_ * F_);
    }
    centre_attention(x, query_keys, w_.padding + m0 * W_, count, W_, H_, F_, ws_.probs.get(), mixed);
    float* context = ws_.other.get() == x ? ws_.tokens.get() : ws_.other.get();  // a buffer x is not in
    for (int64_t h = 0; h < H_; ++h) {  // W_v^h (sum_j p_j x_j): [count, F] x [F, d]
      sgemm(false, true, count, d_, F_, 1.0f, mixed + h * F_, H_ * F_, w_v + h * d_ * F_, F_, 0.0f, context + h * d_,
            F_);
    }
    float* attended = ws_.attended.get();
    linear_no_bias(context, F_, count, l.out_proj_weight, F_, F_, attended);
    residual_layer_norm(centre, W_ * F_, nullptr, 0, attended, F_, count, F_, folded_bias_.data(), l.norm1_weight,
                        l.norm1_bias, l.norm1_eps);
    feed_forward(l, attended, count, out);
  }

  const TemporalWindows& w_;
  const std::vector<EncoderLayerWeights>& layers_;
  const int64_t F_, H_, d_, W_;
  float scale_ = 1.0f;
  Workspace ws_;
  Buffer per_frame_, per_position_;
  std::vector<float> folded_bias_;
};

void check(const TemporalWindows& w, const std::vector<EncoderLayerWeights>& layers, const TemporalEncoderShape& s) {
  auto fail = [](const std::string& what) { throw Error("temporal encoder kernel: " + what); };
  if (layers.empty()) fail("no layers");
  if (s.features <= 0 || s.heads <= 0 || s.features % s.heads != 0) fail("the heads must split the features");
  if (w.radius < 1) fail("the window radius must be at least 1");
  const int64_t W = 2 * w.radius + 1;
  if (w.windows < 0 || w.chunks < 0 || w.chunk_frames < W || w.chunk_stride < w.chunk_frames * s.features)
    fail("chunks of " + std::to_string(w.chunk_frames) + " frames cannot hold windows of " + std::to_string(W));
  for (const auto& l : layers) {
    if (l.feed_forward <= 0) fail("a layer without a feed-forward width");
  }
  for (int64_t m = 0; m < w.windows; ++m) {
    if (w.chunk[m] < 0 || w.chunk[m] >= w.chunks || w.first[m] < 0 || w.first[m] + W > w.chunk_frames)
      fail("window " + std::to_string(m) + " lies outside its chunk");
    if (w.padding[m * W + w.radius]) fail("window " + std::to_string(m) + "'s centre is padding");
  }
}

}  // namespace

void residual_layer_norm(const float* a, int64_t lda, const float* b, int64_t ldb, float* z, int64_t ldz, int64_t rows,
                         int64_t F, const float* bias, const float* gamma, const float* beta, float eps) {
  if (use_avx2_fma()) return residual_layer_norm_avx2(a, lda, b, ldb, z, ldz, rows, F, bias, gamma, beta, eps);
  residual_layer_norm_baseline(a, lda, b, ldb, z, ldz, rows, F, bias, gamma, beta, eps);
}

void temporal_encoder_centres(const TemporalWindows& windows, const std::vector<EncoderLayerWeights>& layers,
                              const TemporalEncoderShape& shape, float* out) {
  check(windows, layers, shape);
  if (windows.windows == 0) return;
  Encoder(windows, layers, shape).run(out);
}

}  // namespace pace::nn

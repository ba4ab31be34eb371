#pragma once
// The GLC-Critic's TempEnc for inference (labelling), eq (3), as plain loops over float arrays
// around BLAS GEMMs: the centre token's output of a stack of LibTorch TransformerEncoderLayers
// (post-norm, GELU, key padding, no dropout) over windows of 2r + 1 frames, computed for a
// list of windows into chunks of consecutive frames (GlcCriticImpl::forward_labelling). No
// autograd, no LibTorch here: glc_critic.cpp hands it the layers' parameters as pointers.
//
// Why: through LibTorch a labelling pass is ~40 operators over [N, 17, 64..192] tensors, each a
// pass over memory, and as much time went to the element-wise ones (the window layout's add, the
// residuals, LayerNorm, GELU) as to the GEMMs (issue 34). Here each layer is its GEMMs plus one
// pass per element-wise chain, and the windows go through the whole stack in blocks small enough
// to stay in cache between them.
//
// What it computes, layer by layer (W = 2r + 1 tokens, F features, H heads of d = F / H):
//   first layer: the in-projection once per frame and once per position (as
//     GlcCriticImpl::first_layer_projection), their sums formed per window by
//     nn::window_attention_forward_native; then out-projection, x + attn -> LayerNorm, feed-forward
//     (GEMM, bias + GELU, GEMM), y + ff -> LayerNorm; every token, or the centre alone when it
//     is also the last layer;
//   middle layers: the same over stored tokens, the in-projection one GEMM;
//   last layer (of two or more): the centre's query only, and, by associativity, no keys or
//     values for the window's tokens: for head h with W_k^h, W_v^h the head's [d, F] rows,
//       score_j = (s q^h W_k^h) . x_j,   context^h = W_v^h (sum_j p_j x_j) + b_v^h,
//     where q^h W_k^h is one [F] vector per centre. The keys' bias adds q^h . b_k^h to every
//     score of a row, which the softmax cancels, so it is left out; the values' bias, weighted
//     by probabilities that sum to 1, is folded into the out-projection's bias
//     (b_o + W_o b_v). This replaces the [N W, F] x [F, 2F] key and value GEMM (a quarter of
//     the TempEnc's FLOPs at the default size) with [N, d] x [d, F] and [N, F] x [F, d] ones.
//
// Numerics: the same function as the LibTorch path (GlcCriticImpl::temporal_centre, the
// reference), equal within float tolerance, not bit for bit. The deviations: the GEMMs' sums
// are OpenBLAS's in another order; the first layer's in-projection bias is added to the
// positions' share instead of the frames'; the last layer's associativity above (its scores sum
// over F products instead of d, it drops q . b_k, and adds b_v through W_o, with q's scale
// applied inside the GEMM); the other layers' attention is window_attention_forward_native
// (fused multiply-adds, the softmax's sum in eight lanes); LayerNorm's mean and variance are
// summed eight lanes at a time;
// GELU's erf is nn/vector_math.h's A&S 7.1.26 (|error| <= 1.5e-7) and the softmax's exp is
// nn/vector_math.h's (about 1 ulp). Tested against LibTorch's TransformerEncoder in
// tests/nn/test_temporal_encoder_kernel.cpp and through the critic in
// tests/critic/test_critic_labelling.cpp: within 1e-5 of the values' scale (the largest
// |value|, at least 1). The same inputs give the same bits every time, at any thread count.
#include <cstdint>
#include <vector>

namespace pace::nn {

// One TransformerEncoderLayer's parameters in LibTorch's layouts (row-major, weight [out, in]).
struct EncoderLayerWeights {
  const float* in_proj_weight = nullptr;   // [3F, F]: the q, k and v rows
  const float* in_proj_bias = nullptr;     // [3F]
  const float* out_proj_weight = nullptr;  // [F, F]
  const float* out_proj_bias = nullptr;    // [F]
  const float* linear1_weight = nullptr;   // [ff, F]
  const float* linear1_bias = nullptr;     // [ff]
  const float* linear2_weight = nullptr;   // [F, ff]
  const float* linear2_bias = nullptr;     // [F]
  const float* norm1_weight = nullptr;     // [F]
  const float* norm1_bias = nullptr;
  const float* norm2_weight = nullptr;
  const float* norm2_bias = nullptr;
  float norm1_eps = 1e-5f;
  float norm2_eps = 1e-5f;
  int64_t feed_forward = 0;  // ff
};

// The windows to encode. Frame t of chunk c is at frames + c * chunk_stride + t * F (the
// encoder's outputs, positions not added). Window m holds frames first[m] .. first[m] + 2r of
// chunk chunk[m], its token j gets positions[j] ([W, F] contiguous) added, and padding[m * W + j]
// says key j is padding (true) or not; the centre token r must not be padding (a pace::Error:
// the critic never masks it, and a query over only padding keys would be NaN).
struct TemporalWindows {
  const float* frames = nullptr;
  int64_t chunks = 0;
  int64_t chunk_frames = 0;  // frames per chunk: every window lies inside its chunk
  int64_t chunk_stride = 0;  // floats between chunks (>= chunk_frames * F)
  const float* positions = nullptr;
  int64_t radius = 0;   // r
  int64_t windows = 0;  // M
  const int64_t* chunk = nullptr;
  const int64_t* first = nullptr;
  const bool* padding = nullptr;  // [M, W]
};

struct TemporalEncoderShape {
  int64_t features = 0;  // F
  int64_t heads = 0;     // H (divides F)
};

// out [M, F] contiguous: the last layer's output at each window's centre token. layers: at
// least one. A pace::Error on inconsistent shapes.
void temporal_encoder_centres(const TemporalWindows& windows, const std::vector<EncoderLayerWeights>& layers,
                              const TemporalEncoderShape& shape, float* out);

// y <- LayerNorm(a + b + (z + bias)) over each of `rows` rows of F, in place in z (row strides
// lda, ldb, ldz; b nullptr: not added; bias nullptr: none): LibTorch's order of the additions of
// a residual and a Linear's output. Exposed for the tests.
void residual_layer_norm(const float* a, int64_t lda, const float* b, int64_t ldb, float* z, int64_t ldz, int64_t rows,
                         int64_t F, const float* bias, const float* gamma, const float* beta, float eps);

}  // namespace pace::nn

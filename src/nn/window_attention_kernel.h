#pragma once
// Multi-head scaled dot-product attention over short windows (the GLC-Critic's TempEnc, eq (3):
// 2r + 1 = 17 tokens of width 64, 4 heads), as plain loops over float arrays: for every window
// n and head h,
//   S = Q K^T (Q already scaled by 1/sqrt(d)),  S_ij = -inf where key j is padding,
//   P = softmax_j(S),  C = P V,
// and the backward pass of the same. Why: LibTorch runs this as a batched matmul of N x H
// tiny [17, 16] x [16, 17] products (one BLAS call each, ~1 us apiece), a masked fill, a
// softmax over rows of 17 and a second batched matmul, plus the head transposes; that was
// most of a labelling pass (issue 14). Here one pass over each window's data does it all.
// No LibTorch here: nn/window_attention.h wraps these loops as an autograd function.
#include <cstdint>

namespace pace::nn {

struct WindowAttentionShape {
  int64_t windows = 0;   // N
  int64_t queries = 0;   // Q: query tokens per window (all W, or 1 for the centre alone)
  int64_t keys = 0;      // W: key and value tokens per window
  int64_t heads = 0;     // H
  int64_t head_dim = 0;  // d; a token's features are H * d wide, head h at [h d, (h + 1) d)
};

// A [N, tokens, H * d] float array whose last dimension is contiguous: element (n, t, f) is at
// data[n * window_stride + t * token_stride + f]. Views into a fused q / k / v projection fit.
//
// The forward pass also reads windows that are never stored (the critic's first layer at
// inference, nn::window_attention_unfolded): windows in groups, window n at
// data + (n / windows_per_group) * group_stride + (n % windows_per_group) * window_stride (one
// group per chunk of overlapping windows), and each token's features computed as
// (stored + position[t]) * scale when position is given, stored * scale when only scale is.
// Such windows are formed 32 at a time in buffers that stay in cache, with the same float
// operations as LibTorch's element-wise add and multiply (one rounding each), so the result is
// the one of the same attention over the stored sums.
struct TokenArray {
  const float* data = nullptr;
  int64_t window_stride = 0;
  int64_t token_stride = 0;
  int64_t first = 0;              // window n of this array is window first + n of the data
  int64_t windows_per_group = 0;  // 0: one group
  int64_t group_stride = 0;
  const float* position = nullptr;  // [tokens, features] rows position_stride apart, or nullptr
  int64_t position_stride = 0;
  float scale = 1.0f;
  bool computed() const { return position != nullptr || scale != 1.0f; }
};

// Forward. padding: [N, W] (1 = padding key; nullptr: none). probs: [N, H, Q, W] out, the
// softmax the backward needs (nullptr: not kept). context: [N, Q, H * d] out, contiguous.
// A query whose keys are all padding, or one of whose scores is NaN, gets NaN (its probs row
// and its context), as LibTorch's softmax of such a row does.
void window_attention_forward(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                              const WindowAttentionShape& shape, float* probs, float* context);

// The same forward pass for the critic's fused labelling path (nn/temporal_encoder_kernel.h):
// built for AVX2 + FMA where the CPU has them (nn/cpu_dispatch.h), scores eight keys at a time,
// the softmax's max and sum over eight lanes. Not the bits of window_attention_forward (the
// sum's order, fused multiply-adds): within float tolerance of it (tested in
// tests/nn/test_temporal_encoder_kernel.cpp). window_attention_forward, which the LibTorch path
// and training use, stays as it was.
void window_attention_forward_native(const TokenArray& q, const TokenArray& k, const TokenArray& v,
                                     const bool* padding, const WindowAttentionShape& shape, float* probs,
                                     float* context);

// (window_attention_backward reads stored windows only: a TokenArray there with groups, a
// position or a scale is a pace::Error.)
// Backward of the same, from the forward's probs and the gradient of context ([N, Q, H * d],
// contiguous). A NaN row of probs gives NaN gradients to its query, keys and values (LibTorch's
// masked fill would hand the query and keys of an all-padding row zeros; the critic never
// builds such a row: a window's centre is never padding). grad_q: [N, Q, H * d], grad_k and grad_v: [N, W, H * d],
// contiguous, written whole (no need to clear them first).
void window_attention_backward(const TokenArray& q, const TokenArray& k, const TokenArray& v, const float* probs,
                               const float* grad_context, const WindowAttentionShape& shape, float* grad_q,
                               float* grad_k, float* grad_v);

}  // namespace pace::nn

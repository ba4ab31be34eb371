#pragma once
// Multi-head attention over short windows as one autograd operator (the loops of
// nn/window_attention_kernel.h): what the TempEnc of the GLC-Critic computes between its
// in-projection and its out-projection, eq (3). Replaces LibTorch's head transposes, two
// batched matmuls of N x H tiny matrices, masked fill and softmax, which were most of a
// labelling pass (issue 14). Numerics: the same formula, up to float summation order and the
// rounding of exp (tested against LibTorch's TransformerEncoder, values and gradients).
// Learning code only (includes LibTorch).
#include <torch/torch.h>

namespace pace::nn {

// q: [N, Q, H * d] (already scaled by 1/sqrt(d)); k, v: [N, W, H * d]; key_padding: [N, W]
// bool, true = a padding key. Any of q, k, v may be a view (a chunk of a fused projection)
// whose last dimension is contiguous. Returns the context [N, Q, H * d], heads side by side
// (LibTorch's MultiheadAttention before its out-projection). Gradients flow to q, k and v;
// there is no second derivative (a backward with create_graph is a pace::Error). Windows are
// split over LibTorch's pool (inline inside a parallel region), the same bits at any count.
torch::Tensor window_attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& key_padding, int64_t heads);

// The same attention, for inference, over windows that are never stored: the critic's first
// layer at labelling (GlcCritic::first_layer_projection), where window n = (c, l) of
// C x L windows holds frames l .. l + W - 1 of chunk c and its token j's in-projection is
//   frame_projection[c, l + j] + position_projection[j]      ([C, L + W - 1, 3F] and [W, 3F]),
// q, k, v being its thirds [0, F), [F, 2F), [2F, 3F), and q then multiplied by q_scale (as
// float). query_token < 0: every token queries (context [N, W, F]); else that token alone
// ([N, 1, F]). key_padding: [N, W]. Each window's sums are formed in a small buffer as the
// kernel reaches it, never as a [N, W, 3F] tensor (6.7 MB at a 512-centre pass), by the same
// float additions and multiplication: the result is bitwise window_attention's over the
// stored windows (tested). No gradient (a pace::Error if one is asked for).
torch::Tensor window_attention_unfolded(const torch::Tensor& frame_projection, const torch::Tensor& position_projection,
                                        double q_scale, const torch::Tensor& key_padding, int64_t heads,
                                        int64_t query_token = -1);

}  // namespace pace::nn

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

}  // namespace pace::nn

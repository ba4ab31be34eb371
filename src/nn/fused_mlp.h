#pragma once
// A plain MLP, Linear -> GELU (exact) -> ... -> Linear, as ONE autograd operator over the
// loops of nn/mlp_kernel.h: a BLAS GEMM per Linear and one fused pass per layer (bias, GELU and
// its derivative forward; the derivative's product and the bias gradient backward). The rest
// of a graph around it (encoders, embeddings, losses) stays LibTorch's.
//
// Numerics: the same function as nn::Mlp's autograd path (the reference), equal within float
// tolerance, not bit for bit: the GEMMs sum in the same BLAS, the bias is added after the
// product instead of into it, and erf is nn/vector_math.h's (|error| <= 1.5e-7). Tested in
// tests/nn/test_fused_mlp.cpp (values and the gradients of the input, weights and biases).
// The same inputs give the same bits every time. Learning code only (includes LibTorch).
#include <torch/torch.h>

#include <vector>

#include "nn/mlp_kernel.h"

namespace pace::nn {

// The layers nn/mlp_kernel.h's passes read, from LibTorch's Linear weights [out, in] and biases
// [out] in order (contiguous float tensors; the pointers live as long as the tensors).
std::vector<DenseLayer> dense_layers(const std::vector<torch::Tensor>& weights,
                                     const std::vector<torch::Tensor>& biases);

// x [N, in] float CPU; weights[l] [out_l, in_l], biases[l] [out_l] (LibTorch's Linear
// parameters, in order), a GELU after every layer but the last. Returns [N, out of the last].
// Gradients flow to x, every weight and every bias that requires one; no second derivative
// (a backward with create_graph is a pace::Error).
torch::Tensor fused_mlp(const torch::Tensor& x, const std::vector<torch::Tensor>& weights,
                        const std::vector<torch::Tensor>& biases);
// The same with the input given as column blocks [N, in_0], [N, in_1], ..., x = their
// concatenation along dim 1, formed inside (no cat operator in the graph): each block gets a
// gradient only if it requires one, one GEMM over its columns of the first weight (the
// policy's head: f(o) and emb(g) do, emb(tau) and a^tau do not).
torch::Tensor fused_mlp(const std::vector<torch::Tensor>& x_blocks, const std::vector<torch::Tensor>& weights,
                        const std::vector<torch::Tensor>& biases);

}  // namespace pace::nn

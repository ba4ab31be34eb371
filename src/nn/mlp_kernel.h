#pragma once
// The forward and backward passes of a fixed MLP, Linear -> GELU -> ... -> Linear (nn/mlp.h
// without LayerNorm or dropout), as rl-tools' fixed networks run them: each Linear is one
// BLAS GEMM (OpenBLAS's sgemm, the library LibTorch's at::mm calls), and everything else of a
// layer is one pass over its output: the bias and GELU (exact, erf) together with GELU's
// derivative in the forward, the derivative's product and the bias gradient in the backward.
// Why: through LibTorch's autograd the same MLP is ~20 operators and graph nodes per step
// (addmm, transposes, gelu, gelu_backward, the bias sums, AccumulateGrad), each a dispatch,
// and GELU's backward computes erf again. No LibTorch here: nn/fused_mlp.h wraps
// these loops as one autograd function, and the policy's sampler runs its Euler steps on their
// passes (its products over nn/packed_gemm.h's packed weights).
//
// Arrays are row-major float. Results agree with LibTorch's autograd within float tolerance
// (summation order inside the GEMMs, the bias added after the product rather than into it,
// the erf approximation of nn/vector_math.h), not bit for bit; for the same inputs on the same
// machine and kernels they are the same bits every time.
#include <cstdint>
#include <vector>

namespace pace::nn {

// C = alpha op(A) op(B) + beta C, row-major: op(A) [m, k], op(B) [k, n], C [m, n]; op(X) is X
// or its transpose; ld* are the row strides of A, B and C as stored.
void sgemm(bool transpose_a, bool transpose_b, int64_t m, int64_t n, int64_t k, float alpha, const float* a,
           int64_t lda, const float* b, int64_t ldb, float beta, float* c, int64_t ldc);

// In place over [rows, cols] (row stride ld): z <- gelu(z + bias), bias [cols] (nullptr: none);
// derivative (nullptr: not wanted) [rows, cols] contiguous gets gelu'(z + bias).
void bias_gelu(float* z, int64_t rows, int64_t cols, int64_t ld, const float* bias, float* derivative);
// In place: y <- y + bias, bias [cols].
void add_bias(float* y, int64_t rows, int64_t cols, int64_t ld, const float* bias);
// In place over [rows, cols] contiguous: g <- g * derivative (the gradient of a GELU's input
// from its output's), and grad_bias [cols] = sum over rows of the product (written, not added).
void gelu_backward_bias_grad(float* g, const float* derivative, int64_t rows, int64_t cols, float* grad_bias);
// grad_bias [cols] = sum over rows of g [rows, cols] contiguous (written, not added).
void column_sums(const float* g, int64_t rows, int64_t cols, float* grad_bias);

// One Linear of the MLP: weight [out, in] (LibTorch's layout), bias [out].
struct DenseLayer {
  const float* weight = nullptr;
  const float* bias = nullptr;
  int64_t in = 0, out = 0;
};

// Forward over x [rows, layers[0].in]. hidden[l] (l < L - 1) gets the activation after layer l's
// GELU, [rows, layers[l].out]; derivative[l] (empty vector: not wanted, inference) gets that
// GELU's derivative at its input, for the backward; out [rows, layers[L - 1].out].
void mlp_forward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers, const std::vector<float*>& hidden,
                 const std::vector<float*>& derivative, float* out);

// The gradient of the input's columns [begin, begin + width): grad [rows, width] contiguous.
// An input whose parts are computed apart (the policy's [f(o); emb(tau); emb(g); a]) asks for
// the blocks that need one only: each block is one GEMM over its columns of the first weight.
struct InputGradBlock {
  float* grad = nullptr;
  int64_t begin = 0, width = 0;
};

// Gradients. Written, not added (the caller accumulates them). grad_out [rows, out of the last
// layer] is read only; x, hidden and derivative are the forward's; scratch holds at least
// 2 * rows * (the widest hidden layer) floats. grad_x: the blocks of the input's gradient
// wanted (empty: none; {{g, 0, in}}: all of it, [rows, in]); grad_weight[l] [out, in],
// grad_bias[l] [out].
void mlp_backward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers,
                  const std::vector<const float*>& hidden, const std::vector<const float*>& derivative,
                  const float* grad_out, const std::vector<InputGradBlock>& grad_x,
                  const std::vector<float*>& grad_weight, const std::vector<float*>& grad_bias, float* scratch);

// One MLP's training pass on these loops with the buffers it keeps for its backward (the hidden
// activations, the GELUs' derivatives, the backward's scratch), reused call after call: the
// policy's graph-free step (policy/graph_free_objective.h) holds one per MLP and thread.
struct MlpTape {
  std::vector<std::vector<float>> hidden, derivative;
  std::vector<float> scratch;
  // mlp_forward over x [rows, layers[0].in] into out; for_backward keeps the derivatives.
  void forward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers, bool for_backward, float* out);
  // mlp_backward of the last forward (with for_backward), x the same input.
  void backward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers, const float* grad_out,
                const std::vector<InputGradBlock>& grad_x, const std::vector<float*>& grad_weight,
                const std::vector<float*>& grad_bias);
};

}  // namespace pace::nn

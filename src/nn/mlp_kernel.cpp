#include "nn/mlp_kernel.h"

#include <algorithm>

#include "nn/cpu_dispatch.h"
#include "nn/vector_math.h"

// OpenBLAS's C interface. Declared here rather than through <cblas.h>, which only the
// reference BLAS's development package installs; the symbol is OpenBLAS's (linked in
// src/nn/CMakeLists.txt: the library LibTorch loads, libopenblas.so.0), so that these GEMMs
// run on the same kernels and the same thread settings as LibTorch's own.
extern "C" void cblas_sgemm(int order, int transa, int transb, int m, int n, int k, float alpha, const float* a,
                            int lda, const float* b, int ldb, float beta, float* c, int ldc);

// Compiled with -fno-math-errno -fno-trapping-math (src/nn/CMakeLists.txt), so that the
// element-wise passes (nn/vector_math.h's selects) vectorise. Each pass runs over independent
// outputs in order; the bias gradient sums the rows in order for every column side by side,
// so the bits do not depend on anything but the inputs.
namespace pace::nn {

namespace {
constexpr int kRowMajor = 101, kNoTrans = 111, kTrans = 112;  // CBLAS_ORDER, CBLAS_TRANSPOSE
}  // namespace

void sgemm(bool transpose_a, bool transpose_b, int64_t m, int64_t n, int64_t k, float alpha, const float* a,
           int64_t lda, const float* b, int64_t ldb, float beta, float* c, int64_t ldc) {
  if (m <= 0 || n <= 0) return;
  if (k <= 0) {  // an empty product: C = beta C (BLAS may leave C untouched for beta 0's NaNs)
    for (int64_t i = 0; i < m; ++i)
      for (int64_t j = 0; j < n; ++j) c[i * ldc + j] = beta == 0.0f ? 0.0f : beta * c[i * ldc + j];
    return;
  }
  cblas_sgemm(kRowMajor, transpose_a ? kTrans : kNoTrans, transpose_b ? kTrans : kNoTrans, static_cast<int>(m),
              static_cast<int>(n), static_cast<int>(k), alpha, a, static_cast<int>(lda), b, static_cast<int>(ldb), beta,
              c, static_cast<int>(ldc));
}

// The element-wise passes in two builds, chosen once by the CPU (nn/cpu_dispatch.h). With AVX2
// they run 8 floats at a time with fused multiply-adds, about 3x the baseline for the GELU
// pass, which was otherwise ~14% of a training step (measured in bench_policy).
#if defined(__GNUC__) && defined(__x86_64__)
bool use_avx2_fma() {
  static const bool supported = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return supported;
}
#else
bool use_avx2_fma() { return false; }
#endif

namespace {
PACE_VECTOR_INLINE void bias_gelu_body(float* z, int64_t rows, int64_t cols, int64_t ld, const float* bias,
                                       float* derivative) {
  for (int64_t r = 0; r < rows; ++r) {
    float* zr = z + r * ld;
    float* dr = derivative ? derivative + r * cols : nullptr;
    if (bias && dr) {
      for (int64_t c = 0; c < cols; ++c) {
        const GeluValue g = gelu_with_derivative(zr[c] + bias[c]);
        zr[c] = g.value;
        dr[c] = g.derivative;
      }
    } else if (bias) {
      for (int64_t c = 0; c < cols; ++c) zr[c] = gelu_with_derivative(zr[c] + bias[c]).value;
    } else if (dr) {
      for (int64_t c = 0; c < cols; ++c) {
        const GeluValue g = gelu_with_derivative(zr[c]);
        zr[c] = g.value;
        dr[c] = g.derivative;
      }
    } else {
      for (int64_t c = 0; c < cols; ++c) zr[c] = gelu_with_derivative(zr[c]).value;
    }
  }
}

PACE_VECTOR_INLINE void gelu_backward_body(float* g, const float* derivative, int64_t rows, int64_t cols,
                                           float* grad_bias) {
  std::fill(grad_bias, grad_bias + cols, 0.0f);
  for (int64_t r = 0; r < rows; ++r) {
    float* gr = g + r * cols;
    const float* dr = derivative + r * cols;
    for (int64_t c = 0; c < cols; ++c) {
      const float v = gr[c] * dr[c];  // dL/dz = dL/dh gelu'(z)
      gr[c] = v;
      grad_bias[c] += v;
    }
  }
}

PACE_AVX2_FMA void bias_gelu_avx2(float* z, int64_t rows, int64_t cols, int64_t ld, const float* bias,
                                  float* derivative) {
  bias_gelu_body(z, rows, cols, ld, bias, derivative);
}
void bias_gelu_baseline(float* z, int64_t rows, int64_t cols, int64_t ld, const float* bias, float* derivative) {
  bias_gelu_body(z, rows, cols, ld, bias, derivative);
}
PACE_AVX2_FMA void gelu_backward_avx2(float* g, const float* derivative, int64_t rows, int64_t cols, float* grad_bias) {
  gelu_backward_body(g, derivative, rows, cols, grad_bias);
}
void gelu_backward_baseline(float* g, const float* derivative, int64_t rows, int64_t cols, float* grad_bias) {
  gelu_backward_body(g, derivative, rows, cols, grad_bias);
}
}  // namespace

void bias_gelu(float* z, int64_t rows, int64_t cols, int64_t ld, const float* bias, float* derivative) {
  if (use_avx2_fma()) return bias_gelu_avx2(z, rows, cols, ld, bias, derivative);
  bias_gelu_baseline(z, rows, cols, ld, bias, derivative);
}

void gelu_backward_bias_grad(float* g, const float* derivative, int64_t rows, int64_t cols, float* grad_bias) {
  if (use_avx2_fma()) return gelu_backward_avx2(g, derivative, rows, cols, grad_bias);
  gelu_backward_baseline(g, derivative, rows, cols, grad_bias);
}

// Sums and a bias: no transcendental, memory-bound; one build.
void add_bias(float* y, int64_t rows, int64_t cols, int64_t ld, const float* bias) {
  for (int64_t r = 0; r < rows; ++r) {
    float* yr = y + r * ld;
    for (int64_t c = 0; c < cols; ++c) yr[c] += bias[c];
  }
}

void column_sums(const float* g, int64_t rows, int64_t cols, float* grad_bias) {
  std::fill(grad_bias, grad_bias + cols, 0.0f);
  for (int64_t r = 0; r < rows; ++r) {
    const float* gr = g + r * cols;
    for (int64_t c = 0; c < cols; ++c) grad_bias[c] += gr[c];
  }
}

void mlp_forward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers, const std::vector<float*>& hidden,
                 const std::vector<float*>& derivative, float* out) {
  const size_t L = layers.size();
  const float* input = x;
  for (size_t l = 0; l < L; ++l) {
    const DenseLayer& d = layers[l];
    const bool last = l + 1 == L;
    float* y = last ? out : hidden[l];
    sgemm(false, true, rows, d.out, d.in, 1.0f, input, d.in, d.weight, d.in, 0.0f, y, d.out);  // x W^T
    if (last) {
      add_bias(y, rows, d.out, d.out, d.bias);
    } else {
      bias_gelu(y, rows, d.out, d.out, d.bias, derivative.empty() ? nullptr : derivative[l]);
    }
    input = y;
  }
}

void mlp_backward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers,
                  const std::vector<const float*>& hidden, const std::vector<const float*>& derivative,
                  const float* grad_out, const std::vector<InputGradBlock>& grad_x,
                  const std::vector<float*>& grad_weight, const std::vector<float*>& grad_bias, float* scratch) {
  const size_t L = layers.size();
  int64_t widest = 0;
  for (size_t l = 0; l + 1 < L; ++l) widest = std::max(widest, layers[l].out);
  // The gradient of layer l's pre-activation z_l, in one of two buffers taking turns (the
  // last layer's is grad_out itself: no GELU after it).
  float* buffers[2] = {scratch, scratch + rows * widest};
  const float* grad_z = grad_out;
  column_sums(grad_out, rows, layers[L - 1].out, grad_bias[L - 1]);
  for (size_t l = L; l-- > 0;) {
    const DenseLayer& d = layers[l];
    const float* input = l == 0 ? x : hidden[l - 1];
    // dL/dW_l = (dL/dz_l)^T input_l, [out, in].
    sgemm(true, false, d.out, d.in, rows, 1.0f, grad_z, d.out, input, d.in, 0.0f, grad_weight[l], d.in);
    if (l == 0) {
      // dL/dx = dL/dz_0 W_0, block by block: dL/dx[:, block] = dL/dz_0 W_0[:, block].
      for (const InputGradBlock& b : grad_x)
        sgemm(false, false, rows, b.width, d.out, 1.0f, grad_z, d.out, d.weight + b.begin, d.in, 0.0f, b.grad, b.width);
      break;
    }
    // dL/dh_{l-1} = dL/dz_l W_l, then through the GELU: dL/dz_{l-1} = dL/dh_{l-1} gelu'(z_{l-1}).
    float* next = buffers[l % 2];
    sgemm(false, false, rows, d.in, d.out, 1.0f, grad_z, d.out, d.weight, d.in, 0.0f, next, d.in);
    gelu_backward_bias_grad(next, derivative[l - 1], rows, d.in, grad_bias[l - 1]);
    grad_z = next;
  }
}

void MlpTape::forward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers, bool for_backward,
                      float* out) {
  const size_t hidden_layers = layers.size() - 1;
  hidden.resize(hidden_layers);
  derivative.resize(for_backward ? hidden_layers : 0);
  std::vector<float*> hidden_ptr, derivative_ptr;
  for (size_t l = 0; l < hidden_layers; ++l) {
    hidden[l].resize(static_cast<size_t>(rows * layers[l].out));
    hidden_ptr.push_back(hidden[l].data());
    if (for_backward) {
      derivative[l].resize(static_cast<size_t>(rows * layers[l].out));
      derivative_ptr.push_back(derivative[l].data());
    }
  }
  mlp_forward(x, rows, layers, hidden_ptr, derivative_ptr, out);
}

void MlpTape::backward(const float* x, int64_t rows, const std::vector<DenseLayer>& layers, const float* grad_out,
                       const std::vector<InputGradBlock>& grad_x, const std::vector<float*>& grad_weight,
                       const std::vector<float*>& grad_bias) {
  std::vector<const float*> hidden_ptr, derivative_ptr;
  int64_t widest = 0;
  for (size_t l = 0; l + 1 < layers.size(); ++l) {
    hidden_ptr.push_back(hidden[l].data());
    derivative_ptr.push_back(derivative[l].data());
    widest = std::max(widest, layers[l].out);
  }
  scratch.resize(static_cast<size_t>(std::max<int64_t>(2 * rows * widest, 1)));
  mlp_backward(x, rows, layers, hidden_ptr, derivative_ptr, grad_out, grad_x, grad_weight, grad_bias, scratch.data());
}

}  // namespace pace::nn

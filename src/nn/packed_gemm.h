#pragma once
// A Linear's weight packed once for many products with few rows, y = alpha x W^T + beta y.
// Why: the policy's sampler multiplies the same head weights by 16 to 48 rows at every Euler
// step, and OpenBLAS packs the whole weight again inside every call (about a third of the
// sampler's GEMM time at these shapes, measured with perf in bench_policy). Packed once per
// call of the sampler, each product is only the multiply-adds.
//
// With AVX2 + FMA (nn/cpu_dispatch.h) the product is a 6 x 16 register-blocked kernel over the
// packed panels, each output summed over k in order with fused multiply-adds; otherwise it is
// nn::sgemm on the unpacked weight. Either way the same function as nn::sgemm within float
// tolerance (summation order), not bit for bit; the same bits every time on one machine.
// Tested against nn::sgemm and a double sum in tests/nn/test_packed_gemm.cpp. Torch-free.
#include <cstdint>
#include <vector>

namespace pace::nn {

class PackedWeight {
 public:
  // weight [out, in] row-major with row stride ld (a column block of a wider weight: ld > in),
  // LibTorch's Linear layout. The weight is copied: it may change after packing. pack() again
  // reuses the storage (a caller that packs at every call keeps one PackedWeight per thread).
  void pack(const float* weight, int64_t out, int64_t in, int64_t ld);
  int64_t in() const { return in_; }
  int64_t out() const { return out_; }
  // y [rows, out] (row stride ldy) = alpha x W^T + beta y, x [rows, in] (row stride ldx).
  // beta is 0 (y is written, whatever it held) or 1 (added to).
  void multiply(const float* x, int64_t rows, int64_t ldx, float alpha, float beta, float* y, int64_t ldy) const;

 private:
  int64_t in_ = 0, out_ = 0;
  // AVX2: panels of 16 outputs, [ceil(out / 16)][in][16], zero past out; otherwise [out, in].
  std::vector<float> packed_;
  bool panels_ = false;
};

}  // namespace pace::nn

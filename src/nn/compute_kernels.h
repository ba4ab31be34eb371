#pragma once
// Which CPU kernels computed this process's numbers.
//
// A seed fixes every draw, so a run is repeatable bit for bit, but only on the same kernels:
// OpenBLAS picks its GEMM kernels by CPU model, and LibTorch its vectorised operators by the
// CPU's instruction set (AVX2 or AVX-512). Each rounds differently, and a training run
// amplifies the first differing bit: the demo's SFT gave 77.2% on one machine and 78.9% on an
// AVX-512 one with OpenBLAS's SkylakeX kernels, 77.2% again with its Haswell kernels
// (docs/experiments.md, session 8). `pace` pins portable kernels by default
// (core/kernel_choice.h); the run folder records these, so that two reports can be told apart.
// Torch-free.
#include <string>

namespace pace {

struct ComputeKernels {
  std::string cpu;            // the CPU's model name (/proc/cpuinfo), "unknown" if unreadable
  std::string torch_kernels;  // LibTorch's vectorised operators: "DEFAULT", "AVX2" or "AVX512"
  std::string blas_core;      // OpenBLAS's kernel set (openblas_get_corename), "unknown" for another BLAS
  bool operator==(const ComputeKernels& o) const {
    return cpu == o.cpu && torch_kernels == o.torch_kernels && blas_core == o.blas_core;
  }
  bool operator!=(const ComputeKernels& o) const { return !(*this == o); }
};

// This process's kernels (LibTorch's choice honours ATEN_CPU_CAPABILITY, OpenBLAS's
// OPENBLAS_CORETYPE, as they do).
ComputeKernels compute_kernels();

// "Intel(R) Xeon(R) Processor, LibTorch AVX512 kernels, OpenBLAS SkylakeX kernels" (inline:
// the torch-free report prints it).
inline std::string describe(const ComputeKernels& kernels) {
  return kernels.cpu + ", LibTorch " + kernels.torch_kernels + " kernels, OpenBLAS " + kernels.blas_core + " kernels";
}

}  // namespace pace

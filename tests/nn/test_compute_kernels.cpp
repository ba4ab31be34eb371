// src/nn/compute_kernels: the kernels named are the ones chosen (core/kernel_choice.h), and the
// CPU is the one /proc/cpuinfo names.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>
#include <string>

#include "nn/compute_kernels.h"

namespace pace {
namespace {

// The first "flags" line of /proc/cpuinfo, as a set of words.
std::set<std::string> cpu_flags() {
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  std::set<std::string> flags;
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("flags", 0) != 0) continue;
    std::istringstream words(line.substr(line.find(':') + 1));
    for (std::string w; words >> w;) flags.insert(w);
    break;
  }
  return flags;
}

// This program started through core/kernel_choice.h (tests/support/test_main.cpp): on a CPU
// with AVX2 and FMA it computes with the portable kernels, unless told otherwise.
TEST(ComputeKernels, ATestProgramComputesWithThePortableKernels) {
  const char* mode = std::getenv("PACE_KERNELS");
  if (mode && std::string(mode) != "portable") GTEST_SKIP() << "PACE_KERNELS=" << mode;
  const std::set<std::string> f = cpu_flags();
  if (!f.count("avx2") || !f.count("fma")) GTEST_SKIP() << "no AVX2 and FMA: native kernels";
  const ComputeKernels k = compute_kernels();
  ASSERT_NE(std::getenv("ATEN_CPU_CAPABILITY"), nullptr);
  ASSERT_NE(std::getenv("OPENBLAS_CORETYPE"), nullptr);
  if (std::string(std::getenv("ATEN_CPU_CAPABILITY")) == "avx2") {
    EXPECT_EQ(k.torch_kernels, "AVX2");
  }
#ifdef PACE_EXPECT_OPENMP_BLAS
  if (std::string(std::getenv("OPENBLAS_CORETYPE")) == "Haswell") {
    EXPECT_EQ(k.blas_core, "Haswell");
  }
#endif
}

TEST(ComputeKernels, NameTheCpuModelAndTheBlasKernels) {
  const ComputeKernels k = compute_kernels();
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line, model = "unknown";
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("model name", 0) == 0) {
      model = line.substr(line.find_first_not_of(" \t", line.find(':') + 1));
      break;
    }
  }
  EXPECT_EQ(k.cpu, model);
#ifdef PACE_EXPECT_OPENMP_BLAS
  // OpenBLAS is loaded (through LibTorch) and names a kernel set of its DYNAMIC_ARCH build.
  EXPECT_NE(k.blas_core, "unknown");
  EXPECT_FALSE(k.blas_core.empty());
#endif
  EXPECT_EQ(describe(k), k.cpu + ", LibTorch " + k.torch_kernels + " kernels, OpenBLAS " + k.blas_core + " kernels");
  ComputeKernels other = k;
  other.blas_core += "x";
  EXPECT_NE(other, k);
}

}  // namespace
}  // namespace pace

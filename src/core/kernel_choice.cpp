#include "core/kernel_choice.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace pace {

namespace {
// LibTorch's and OpenBLAS's names of the portable kernels.
constexpr const char* kPortableTorchKernels = "avx2";
constexpr const char* kPortableBlasCore = "Haswell";
}  // namespace

bool choose_kernels(char** argv) {
  const char* choice = std::getenv("PACE_KERNELS");
  const std::string mode = choice ? choice : "portable";
  if (mode == "native") return true;
  if (mode != "portable") {
    std::fprintf(stderr, "pace: error: PACE_KERNELS: must be portable or native, got '%s'\n", mode.c_str());
    return false;
  }
  // A CPU without AVX2 and FMA cannot run them, nor can another architecture: it computes
  // natively (machine.json says so).
#if defined(__x86_64__) || defined(__i386__)
  __builtin_cpu_init();
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) return true;
#else
  return true;
#endif
  // LibTorch reads its variable at its first operator: setting it now is in time.
  setenv("ATEN_CPU_CAPABILITY", kPortableTorchKernels, /*overwrite=*/0);
  if (std::getenv("OPENBLAS_CORETYPE")) return true;  // pinned already (by us before the exec, or by the user)
  setenv("OPENBLAS_CORETYPE", kPortableBlasCore, 0);
  execv("/proc/self/exe", argv);
  // Only on failure (no /proc): go on with the kernels OpenBLAS chose.
  std::fprintf(stderr, "pace: warning: could not re-execute to pin OpenBLAS's kernels (%s); its GEMMs use the CPU's own\n",
               std::strerror(errno));
  unsetenv("OPENBLAS_CORETYPE");
  return true;
}

}  // namespace pace

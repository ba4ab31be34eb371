#include "nn/torch_runtime.h"

#include <ATen/Parallel.h>
#include <ATen/Version.h>
#include <dlfcn.h>
#include <malloc.h>
#include <torch/version.h>

#include <mutex>

#include "core/error.h"
#include "core/log.h"

namespace pace {

namespace {

// OpenBLAS's control functions, looked up at run time: LibTorch loads OpenBLAS (through
// libblas.so.3), this program does not link it, and a different BLAS must not break the build.
struct OpenBlasControl {
  int (*get_parallel)() = nullptr;  // 0 sequential, 1 pthread, 2 OpenMP
  void (*set_num_threads)(int) = nullptr;
  int (*get_num_threads)() = nullptr;
  char* (*get_corename)() = nullptr;
};

const OpenBlasControl& openblas() {
  static const OpenBlasControl control = [] {
    OpenBlasControl c;
    c.get_parallel = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "openblas_get_parallel"));
    c.set_num_threads = reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "openblas_set_num_threads"));
    c.get_num_threads = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "openblas_get_num_threads"));
    c.get_corename = reinterpret_cast<char* (*)()>(dlsym(RTLD_DEFAULT, "openblas_get_corename"));
    return c;
  }();
  return control;
}

// glibc serves blocks above its mmap threshold (128 KiB, rising to at most 32 MiB) with
// fresh mmap'd pages and unmaps them when freed; a forward pass over 512 windows allocates
// such tensors by the dozen, and page faults and zeroing of new pages took a third of
// labelling's time. Keeping blocks up to 256 MiB in the heap, and trimming it only above
// 512 MiB, reuses the same pages pass after pass. Numerics do not depend on it.
void keep_tensor_memory() {
  static std::once_flag once;
  std::call_once(once, [] {
    mallopt(M_MMAP_THRESHOLD, 256 << 20);
    mallopt(M_TRIM_THRESHOLD, 512 << 20);
  });
}

}  // namespace

BlasThreading blas_threading() {
  const auto& c = openblas();
  if (!c.get_parallel) return BlasThreading::kUnknown;
  switch (c.get_parallel()) {
    case 0:
      return BlasThreading::kSequential;
    case 1:
      return BlasThreading::kPthread;
    case 2:
      return BlasThreading::kOpenMp;
    default:
      return BlasThreading::kUnknown;
  }
}

std::string blas_threading_name(BlasThreading threading) {
  switch (threading) {
    case BlasThreading::kSequential:
      return "sequential";
    case BlasThreading::kPthread:
      return "pthread";
    case BlasThreading::kOpenMp:
      return "OpenMP";
    case BlasThreading::kUnknown:
      break;
  }
  return "unknown";
}

std::string blas_core() {
  const auto& c = openblas();
  const char* name = c.get_corename ? c.get_corename() : nullptr;
  return name && *name ? std::string(name) : "unknown";
}

int blas_threads() {
  const auto& c = openblas();
  if (!c.get_num_threads) return -1;
  // The OpenMP build re-reads omp_get_max_threads() at each call; its own counter lags until
  // the next GEMM, so report what that GEMM will use.
  if (blas_threading() == BlasThreading::kOpenMp) return at::get_num_threads();
  return c.get_num_threads();
}

void set_torch_threads(int num_threads) {
  if (num_threads <= 0) throw Error("threads must be positive, got " + std::to_string(num_threads));
  keep_tensor_memory();
  // Only a change: at::set_num_threads rebuilds LibTorch's pthreadpool at every call (even to
  // the same count), and the new pool's worker spins for milliseconds on a core the caller
  // needs (every training stage sets its threads as it starts).
  if (at::get_num_threads() != num_threads) at::set_num_threads(num_threads);
  // Inter-op threads can be set once per process, before any parallel work.
  static std::once_flag interop_once;
  std::call_once(interop_once, [num_threads] { at::set_num_interop_threads(num_threads); });
  const BlasThreading threading = blas_threading();
  if (threading == BlasThreading::kPthread) {
    // A second pool would spin beside LibTorch's: keep the BLAS on the calling thread.
    openblas().set_num_threads(1);
    static std::once_flag warned;
    if (num_threads > 1) {
      std::call_once(warned, [] {
        log().warn("the loaded OpenBLAS has its own pthread pool; GEMMs run on one thread (install "
                   "libopenblas0-openmp and rebuild for GEMMs on LibTorch's threads)");
      });
    }
  } else if (threading == BlasThreading::kOpenMp) {
    // Follows omp_set_num_threads by itself; setting it keeps openblas_get_num_threads honest.
    openblas().set_num_threads(num_threads);
  }
}

int torch_threads() { return at::get_num_threads(); }

std::string torch_runtime_summary() {
  std::string config = at::show_config();
  std::string blas = "unknown";
  auto pos = config.find("BLAS_INFO=");
  if (pos != std::string::npos) {
    auto end = config.find_first_of(", \n", pos);
    blas = config.substr(pos + 10, end - pos - 10);
  }
  return "LibTorch " + std::to_string(TORCH_VERSION_MAJOR) + "." + std::to_string(TORCH_VERSION_MINOR) + "." +
         std::to_string(TORCH_VERSION_PATCH) + ", BLAS " + blas + " (" + blas_threading_name(blas_threading()) +
         "), intra-op threads " + std::to_string(at::get_num_threads());
}

}  // namespace pace

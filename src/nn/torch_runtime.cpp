#include "nn/torch_runtime.h"

#include <ATen/Parallel.h>
#include <ATen/Version.h>
#include <torch/version.h>

#include <mutex>

#include "core/error.h"

namespace pace {

void set_torch_threads(int num_threads) {
  if (num_threads <= 0) throw Error("threads must be positive, got " + std::to_string(num_threads));
  at::set_num_threads(num_threads);
  // Inter-op threads can be set once per process, before any parallel work.
  static std::once_flag interop_once;
  std::call_once(interop_once, [num_threads] { at::set_num_interop_threads(num_threads); });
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
  return "LibTorch " + std::to_string(TORCH_VERSION_MAJOR) + "." + std::to_string(TORCH_VERSION_MINOR) + "." + std::to_string(TORCH_VERSION_PATCH) + ", BLAS " + blas + ", intra-op threads " +
         std::to_string(at::get_num_threads());
}

}  // namespace pace

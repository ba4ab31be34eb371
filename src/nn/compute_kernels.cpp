#include "nn/compute_kernels.h"

#include <ATen/Version.h>

#include <fstream>

#include "nn/torch_runtime.h"

namespace pace {

namespace {

std::string cpu_model_name() {
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("model name", 0) != 0) continue;
    const auto colon = line.find(':');
    if (colon == std::string::npos) break;
    const auto begin = line.find_first_not_of(" \t", colon + 1);
    if (begin == std::string::npos) break;
    return line.substr(begin);
  }
  return "unknown";
}

// LibTorch does not export its capability query; its configuration text names the choice
// ("CPU capability usage: AVX2"; "NO AVX" for its default, unvectorised kernels).
std::string torch_kernel_name() {
  const std::string config = at::show_config();
  const std::string key = "CPU capability usage: ";
  const auto pos = config.find(key);
  if (pos == std::string::npos) return "unknown";
  const auto begin = pos + key.size();
  const std::string name = config.substr(begin, config.find('\n', begin) - begin);
  return name == "NO AVX" ? "DEFAULT" : name;
}

}  // namespace

ComputeKernels compute_kernels() { return {cpu_model_name(), torch_kernel_name(), blas_core()}; }

}  // namespace pace

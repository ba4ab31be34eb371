#pragma once
// The machine's measured sgemm rate, the yardstick of the benchmarks' `gemm_frac` counters:
// the median of a few 512^3 products through LibTorch's BLAS at `threads` threads, measured
// once per thread count per process (after a warm-up), GFLOP/s.
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <vector>

#include "nn/torch_runtime.h"

namespace pace::bench {

inline double sgemm_gflops(int threads) {
  static std::map<int, double> measured;
  auto it = measured.find(threads);
  if (it != measured.end()) return it->second;
  const int saved = torch_threads();
  set_torch_threads(threads);
  torch::NoGradGuard no_grad;
  const int64_t n = 512;
  torch::Tensor a = torch::randn({n, n}), b = torch::randn({n, n}), c = torch::empty({n, n});
  for (int i = 0; i < 3; ++i) torch::mm_out(c, a, b);
  std::vector<double> rates;
  for (int rep = 0; rep < 7; ++rep) {
    const int reps = 8;
    auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < reps; ++i) torch::mm_out(c, a, b);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rates.push_back(2.0 * n * n * n * reps / s / 1e9);
  }
  std::sort(rates.begin(), rates.end());
  set_torch_threads(saved);
  return measured[threads] = rates[rates.size() / 2];
}

}  // namespace pace::bench

// src/nn/torch_runtime: one thread pool for LibTorch and the BLAS, and results that do not
// depend on the number of threads.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "nn/torch_runtime.h"

namespace pace {
namespace {

struct ThreadsGuard {
  int saved = torch_threads();
  ~ThreadsGuard() { set_torch_threads(saved); }
};

#ifdef PACE_EXPECT_OPENMP_BLAS
// The build links the OpenMP OpenBLAS through the executables' RPATH (CMakeLists.txt): if the
// pthread build were loaded instead, its pool would spin beside LibTorch's.
TEST(TorchRuntime, LoadsTheOpenMpBlas) {
  EXPECT_EQ(blas_threading(), BlasThreading::kOpenMp) << torch_runtime_summary();
  EXPECT_NE(torch_runtime_summary().find("(OpenMP)"), std::string::npos) << torch_runtime_summary();
}
#endif

TEST(TorchRuntime, BlasFollowsLibTorchThreads) {
  ThreadsGuard guard;
  for (int n : {1, 2, 1}) {
    set_torch_threads(n);
    EXPECT_EQ(torch_threads(), n);
    switch (blas_threading()) {
      case BlasThreading::kOpenMp:
        EXPECT_EQ(blas_threads(), n);  // the same pool, the same size
        break;
      case BlasThreading::kPthread:
        EXPECT_EQ(blas_threads(), 1);  // pinned: never a second pool
        break;
      default:
        break;
    }
  }
  EXPECT_THROW(set_torch_threads(0), std::exception);
}

// The kernels a forward pass uses agree at 1 and 2 threads up to float summation order: not
// bit for bit, because OpenBLAS takes a different sgemm kernel (its small-matrix path) on one
// thread than when it splits a GEMM across threads.
TEST(TorchRuntime, ResultsDoNotDependOnThreads) {
  ThreadsGuard guard;
  torch::manual_seed(3);
  torch::Tensor a = torch::randn({1024, 96}), b = torch::randn({96, 160}), c = torch::randn({1024, 160});
  auto compute = [&] {
    std::vector<torch::Tensor> r;
    r.push_back(torch::addmm(c, a, b));
    r.push_back(torch::gelu(r.back()));
    r.push_back(torch::layer_norm(r.back(), {160}));
    r.push_back(torch::softmax(r.back(), 1));
    r.push_back(r.back().matmul(b.t()));
    return r;
  };
  set_torch_threads(1);
  auto one = compute();
  set_torch_threads(2);
  auto two = compute();
  for (size_t i = 0; i < one.size(); ++i)
    EXPECT_TRUE(torch::allclose(one[i], two[i], 1e-5, 1e-5)) << "step " << i << ": " << (one[i] - two[i]).abs().max().item<float>();
  // Not a copy of the one-thread result: the two runs really computed on their own.
  EXPECT_FALSE(one.front().is_same(two.front()));
}

}  // namespace
}  // namespace pace

// FusedAdamW and clip_grad_norm against LibTorch's own torch::optim::AdamW and
// torch::nn::utils::clip_grad_norm_, an independent implementation of the same formulas.
#include "nn/fused_adamw.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "nn/adamw_kernel.h"
#include "nn/data_parallel_shards.h"

namespace pace::nn {
namespace {

std::vector<torch::Tensor> make_parameters() {
  torch::manual_seed(3);
  return {torch::randn({7, 5}), torch::randn({5}), torch::randn({3, 4, 2}), torch::randn({1}), torch::randn({11})};
}

std::vector<torch::Tensor> clones(const std::vector<torch::Tensor>& ps) {
  std::vector<torch::Tensor> out;
  for (const auto& p : ps) out.push_back(p.detach().clone().requires_grad_(true));
  return out;
}

// Two groups (the second without weight decay, another rate), gradients drawn afresh each step;
// parameter 4 gets no gradient on odd steps, so its step count falls behind the others'.
template <class Optimizer>
std::vector<torch::Tensor> run_steps(std::vector<torch::Tensor> ps, int steps, ShardThreads* threads = nullptr) {
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(std::vector<torch::Tensor>{ps[0], ps[1], ps[4]},
                      std::make_unique<torch::optim::AdamWOptions>(torch::optim::AdamWOptions(3e-3).weight_decay(0.05)));
  groups.emplace_back(std::vector<torch::Tensor>{ps[2], ps[3]},
                      std::make_unique<torch::optim::AdamWOptions>(torch::optim::AdamWOptions(1e-2).weight_decay(0.0)));
  Optimizer optimizer(std::move(groups), torch::optim::AdamWOptions(1e-3));
  if constexpr (std::is_same_v<Optimizer, FusedAdamW>) optimizer.set_threads(threads);
  at::Generator g = at::detail::createCPUGenerator(11);
  for (int t = 1; t <= steps; ++t) {
    for (size_t i = 0; i < ps.size(); ++i) {
      torch::Tensor grad = at::normal(0.0, 1.0, ps[i].sizes(), g);
      if (i == 4 && t % 2 == 1)
        ps[i].mutable_grad() = torch::Tensor();
      else
        ps[i].mutable_grad() = grad;
    }
    for (auto& group : optimizer.param_groups()) {
      auto& o = static_cast<torch::optim::AdamWOptions&>(group.options());
      o.lr(o.lr() * 0.97);  // the trainers change the rate every step
    }
    optimizer.step();
  }
  return ps;
}

TEST(FusedAdamW, FollowsLibTorchsAdamW) {
  const auto start = make_parameters();
  const auto reference = run_steps<torch::optim::AdamW>(clones(start), 40);
  const auto fused = run_steps<FusedAdamW>(clones(start), 40);
  for (size_t i = 0; i < start.size(); ++i) {
    const double moved = (reference[i] - start[i]).abs().max().item<double>();
    EXPECT_GT(moved, 1e-3) << "parameter " << i << " did not move: the test would not see a wrong update";
    EXPECT_TRUE(torch::allclose(fused[i], reference[i], 1e-6, 1e-7))
        << "parameter " << i << ": max difference " << (fused[i] - reference[i]).abs().max().item<double>();
  }
}

TEST(FusedAdamW, SharedOutOverThreadsGivesTheSameBits) {
  const auto start = make_parameters();
  const auto alone = run_steps<FusedAdamW>(clones(start), 10);
  for (int shards : {2, 3}) {
    ShardThreads threads(shards);
    const auto shared = run_steps<FusedAdamW>(clones(start), 10, &threads);
    for (size_t i = 0; i < start.size(); ++i) EXPECT_TRUE(torch::equal(shared[i], alone[i])) << shards << " " << i;
  }
}

// The kernel's build for this CPU (eight lanes with AVX2) rounds as the formula does in plain
// float, element by element: the same bits, for lengths that leave every tail of its lanes.
TEST(FusedAdamW, KernelGivesTheBitsOfTheScalarFormula) {
  AdamWStepScalars s;
  s.decay = 1.0f - 3e-3f * 0.05f;
  s.sqrt_bias_correction2 = std::sqrt(1.0f - 0.999f * 0.999f);
  s.neg_step_size = -3e-3f / (1.0f - 0.9f * 0.9f);
  for (int64_t n : {1, 7, 8, 9, 31, 1000}) {
    torch::manual_seed(n);
    const torch::Tensor g = torch::randn({n}), p0 = torch::randn({n}), m0 = torch::randn({n}) * 0.1,
                        v0 = torch::rand({n}) * 0.01;
    torch::Tensor p = p0.clone(), m = m0.clone(), v = v0.clone();
    adamw_update(p.data_ptr<float>(), g.data_ptr<float>(), m.data_ptr<float>(), v.data_ptr<float>(), n, s);
    for (int64_t i = 0; i < n; ++i) {
      const float gi = g[i].item<float>();
      const float mi = m0[i].item<float>() * s.beta1 + s.one_minus_beta1 * gi;
      const float vi = v0[i].item<float>() * s.beta2 + s.one_minus_beta2 * (gi * gi);
      const float pi = p0[i].item<float>() * s.decay + s.neg_step_size * (mi / (std::sqrt(vi) / s.sqrt_bias_correction2 + s.eps));
      EXPECT_EQ(m[i].item<float>(), mi) << n << " " << i;
      EXPECT_EQ(v[i].item<float>(), vi) << n << " " << i;
      EXPECT_EQ(p[i].item<float>(), pi) << n << " " << i;
    }
  }
}

TEST(FusedAdamW, AGraphSavedBeforeTheStepRefusesToBackwardAfterIt) {
  torch::Tensor w = torch::randn({4}).requires_grad_(true);
  FusedAdamW optimizer({w}, torch::optim::AdamWOptions(1e-2));
  torch::Tensor kept = (w * w).sum();  // saves w for its backward
  w.mutable_grad() = torch::ones({4});
  optimizer.step();
  EXPECT_THROW(kept.backward(), c10::Error);
}

TEST(FusedAdamW, RefusesAmsgrad) {
  auto ps = clones(make_parameters());
  EXPECT_THROW(FusedAdamW(ps, torch::optim::AdamWOptions(1e-3).amsgrad(true)), Error);
}

TEST(ClipGradNorm, MatchesLibTorchsClipping) {
  for (double max_norm : {0.5, 1e6}) {  // clipping, and a norm far below the bound (no scaling)
    auto a = clones(make_parameters());
    auto b = clones(make_parameters());
    torch::manual_seed(5);
    for (size_t i = 0; i < a.size(); ++i) {
      torch::Tensor g = torch::randn(a[i].sizes());
      a[i].mutable_grad() = g.clone();
      b[i].mutable_grad() = g.clone();
    }
    // A transposed (non-contiguous) gradient takes the fallback path.
    a[0].mutable_grad() = a[0].grad().t().contiguous().t();
    const double want = torch::nn::utils::clip_grad_norm_(b, max_norm);
    const double got = clip_grad_norm(a, max_norm);
    EXPECT_NEAR(got, want, 1e-5 * want);
    for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::allclose(a[i].grad(), b[i].grad(), 1e-6, 1e-8)) << i;
  }
}

TEST(ClipGradNorm, ThreadsShareTheWork) {
  auto a = clones(make_parameters());
  auto b = clones(make_parameters());
  torch::manual_seed(6);
  for (size_t i = 0; i < a.size(); ++i) {
    torch::Tensor g = torch::randn(a[i].sizes()) * 10.0;
    a[i].mutable_grad() = g.clone();
    b[i].mutable_grad() = g.clone();
  }
  ShardThreads threads(2);
  const double alone = clip_grad_norm(a, 1.0);
  const double shared = clip_grad_norm(b, 1.0, &threads);
  EXPECT_NEAR(shared, alone, 1e-12 * alone);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::allclose(a[i].grad(), b[i].grad(), 1e-7, 0.0)) << i;
  // Clipped: the gradients' norm is now the bound.
  double squares = 0.0;
  for (const auto& p : a) squares += p.grad().pow(2).sum().item<double>();
  EXPECT_NEAR(std::sqrt(squares), 1.0, 1e-5);
}

}  // namespace
}  // namespace pace::nn

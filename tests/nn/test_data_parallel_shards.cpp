// src/nn/data_parallel_shards: shard bounds, shard threads (each shard on its own thread, the
// lowest failing shard's exception rethrown, LibTorch's pool at one thread while they live),
// and replicas that read the master's weights and whose gradients add up to the whole batch's.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <mutex>
#include <set>
#include <stdexcept>
#include <chrono>
#include <thread>

#include "nn/data_parallel_shards.h"
#include "nn/torch_runtime.h"

namespace pace::nn {
namespace {

TEST(ShardBounds, ContiguousNearEqualPartsInOrder) {
  std::vector<std::pair<int64_t, int64_t>> parts;
  for (int s = 0; s < 3; ++s) parts.push_back(shard_bounds(7, s, 3));
  EXPECT_EQ(parts, (std::vector<std::pair<int64_t, int64_t>>{{0, 3}, {3, 5}, {5, 7}}));
  EXPECT_EQ(shard_bounds(1, 0, 2), (std::pair<int64_t, int64_t>{0, 1}));
  EXPECT_EQ(shard_bounds(1, 1, 2), (std::pair<int64_t, int64_t>{1, 1}));  // an empty shard
  EXPECT_EQ(shard_bounds(8, 1, 2), (std::pair<int64_t, int64_t>{4, 8}));
}

TEST(ReductionPart, EveryParameterInExactlyOnePartInOrder) {
  const std::vector<int64_t> sizes{65536, 256, 256, 46592, 70, 17920, 0, 64};
  for (int parts : {1, 2, 3, 5, 12}) {
    size_t next = 0;
    for (int p = 0; p < parts; ++p) {
      const auto [begin, end] = reduction_part(sizes, p, parts);
      if (begin == end) continue;  // a part may be empty (one tensor spans it)
      EXPECT_EQ(begin, next) << parts << " parts, part " << p;
      next = end;
    }
    EXPECT_EQ(next, sizes.size()) << parts << " parts";
  }
  // Two parts of about equal size: the 65,536-element tensor alone, then the rest (65,158).
  EXPECT_EQ(reduction_part(sizes, 0, 2), (std::pair<size_t, size_t>{0, 1}));
  EXPECT_EQ(reduction_part(sizes, 1, 2), (std::pair<size_t, size_t>{1, 8}));
}

TEST(ShardThreads, EveryShardOnItsOwnThreadAndLibTorchAtOneThreadMeanwhile) {
  const int saved = torch_threads();
  set_torch_threads(2);
  {
    ShardThreads threads(3);
    EXPECT_EQ(torch_threads(), 1);
    for (int round = 0; round < 3; ++round) {
      std::mutex mutex;
      std::set<std::thread::id> ids;
      std::vector<int> ran(3, 0);
      threads.run([&](int s) {
        std::lock_guard<std::mutex> lock(mutex);
        ids.insert(std::this_thread::get_id());
        ++ran[static_cast<size_t>(s)];
      });
      EXPECT_EQ(ran, (std::vector<int>{1, 1, 1}));
      EXPECT_EQ(ids.size(), 3u);
      EXPECT_EQ(ids.count(std::this_thread::get_id()), 1u);  // shard 0 is the caller
    }
    // The lowest failing shard's error, after all shards ran; the threads still work after.
    std::vector<int> ran(3, 0);
    try {
      threads.run([&](int s) {
        ran[static_cast<size_t>(s)] = 1;
        if (s >= 1) throw std::runtime_error("shard " + std::to_string(s));
      });
      ADD_FAILURE() << "no exception";
    } catch (const std::runtime_error& e) {
      EXPECT_STREQ(e.what(), "shard 1");
    }
    EXPECT_EQ(ran, (std::vector<int>{1, 1, 1}));
    int count = 0;
    std::mutex mutex;
    threads.run([&](int) {
      std::lock_guard<std::mutex> lock(mutex);
      ++count;
    });
    EXPECT_EQ(count, 3);
  }
  EXPECT_EQ(torch_threads(), 2);  // restored when the shard threads end
  set_torch_threads(saved);
}

// A waiting thread first spins, then blocks (data_parallel_shards.h): runs back to back stay
// on the spinning path, runs after a pause longer than the spin find the workers blocked, and
// a shard that outlasts the caller's spin is waited for on the blocking path. Every run must
// see every shard's writes, on all three paths.
TEST(ShardThreads, RunsBackToBackAfterPausesAndWithSlowShardsAllComplete) {
  ShardThreads threads(2);
  std::vector<int64_t> sums(2, 0);
  int64_t expected = 0;
  for (int run = 0; run < 2000; ++run) {  // back to back: the spinning path
    threads.run([&](int s) { sums[static_cast<size_t>(s)] += run; });
    expected += run;
    ASSERT_EQ(sums[0], expected);
    ASSERT_EQ(sums[1], expected);
  }
  for (int run = 0; run < 3; ++run) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));  // workers now blocked
    threads.run([&](int s) { sums[static_cast<size_t>(s)] += 1; });
    ++expected;
    ASSERT_EQ(sums[1], expected);
  }
  // Shard 1 sleeps past the caller's spin: the caller blocks until it is done.
  threads.run([&](int s) {
    if (s == 1) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    sums[static_cast<size_t>(s)] += 1;
  });
  ++expected;
  EXPECT_EQ(sums[0], expected);
  EXPECT_EQ(sums[1], expected);
}

struct Net : torch::nn::Module {
  torch::nn::Linear a{nullptr}, b{nullptr};
  torch::Tensor scale;
  Net() {
    a = register_module("a", torch::nn::Linear(4, 8));
    b = register_module("b", torch::nn::Linear(8, 1));
    scale = register_buffer("scale", torch::ones({4}));
  }
  torch::Tensor forward(const torch::Tensor& x) { return b->forward(torch::tanh(a->forward(x * scale))); }
};

TEST(ShardReplicas, ReadTheMastersWeightsAndSumToTheWholeBatchGradient) {
  torch::manual_seed(3);
  auto master = std::make_shared<Net>();
  const torch::Tensor x = torch::randn({10, 4}), y = torch::randn({10, 1});
  const torch::Tensor before = torch::rand({1});  // the generator's next draw without replicas
  torch::manual_seed(3);
  master = std::make_shared<Net>();
  torch::randn({10, 4});
  torch::randn({10, 1});
  ShardReplicas<std::shared_ptr<Net>> replicas(master, 3, [] { return std::make_shared<Net>(); });
  EXPECT_TRUE(torch::equal(torch::rand({1}), before));  // building replicas drew nothing
  // Once linked, in-place changes of the master (an optimiser step, a normalisation fit) reach
  // the replicas without another link.
  replicas.link();
  {
    torch::NoGradGuard no_grad;
    master->a->weight.add_(0.5);
    master->scale.fill_(2.0);
  }
  for (int s = 0; s < 3; ++s) {
    EXPECT_NE(replicas.module(s).get(), master.get());  // every shard runs on a replica
    EXPECT_TRUE(torch::equal(replicas.module(s)->a->weight, master->a->weight));
    EXPECT_TRUE(torch::equal(replicas.module(s)->scale, master->scale));
  }
  // Whole-batch gradient of the mean squared error.
  torch::nn::functional::mse_loss(master->forward(x), y).backward();
  std::vector<torch::Tensor> whole;
  for (auto& p : master->parameters()) whole.push_back(p.grad().clone());
  master->zero_grad();
  ShardThreads threads(3);
  // Each shard's share of the batch mean: its squared errors over the whole batch's size.
  const auto shard_loss = [&](int s) {
    const auto [begin, end] = shard_bounds(10, s, 3);
    auto& net = replicas.module(s);
    ((net->forward(x.slice(0, begin, end)) - y.slice(0, begin, end)).pow(2).sum() / 10.0).backward();
  };
  const auto shard_backward = [&] {
    threads.run([&](int s) {
      zero_gradients(replicas.module(s)->parameters());
      shard_loss(s);
    });
  };
  shard_backward();
  replicas.reduce_gradients();
  std::vector<torch::Tensor> serial;
  for (auto& p : master->parameters()) serial.push_back(p.grad().clone());
  const auto master_gradient_is = [&](const std::vector<torch::Tensor>& want, const char* what) {
    for (size_t k = 0; k < want.size(); ++k)
      EXPECT_TRUE(torch::equal(master->parameters()[k].grad(), want[k])) << what << ", tensor " << k;
  };
  // The reduction shared out over the shard threads adds the same terms in the same order, and
  // writes the master's gradient: what it held before does not enter (no zero fill needed).
  const auto spoil_master_gradient = [&] {
    torch::NoGradGuard no_grad;
    for (auto& p : master->parameters()) p.mutable_grad().fill_(7.0);
  };
  spoil_master_gradient();
  shard_backward();
  replicas.reduce_gradients(&threads);
  master_gradient_is(serial, "reduced on the shard threads");
  // run_shards: link, zero each replica's gradient, the shards' backward, the reduction; step
  // after step the same gradient (nothing carried over from the last step).
  for (int step = 0; step < 2; ++step) {
    spoil_master_gradient();
    replicas.run_shards(threads, shard_loss);
    master_gradient_is(serial, "run_shards");
  }
  size_t i = 0;
  for (auto& p : master->parameters()) {
    EXPECT_LT((p.grad() - whole[i]).abs().max().item<double>(), 1e-6);
    EXPECT_GT(whole[i].abs().max().item<double>(), 1e-4);  // not vacuous
    ++i;
  }
  // A body that writes its replica's gradient (kWritten) gets no zero fill: a replica's spoiled
  // gradient, overwritten by the body, leaves the same sum.
  for (int s = 0; s < 3; ++s) {
    torch::NoGradGuard no_grad;
    for (auto& p : replicas.module(s)->parameters()) p.mutable_grad().fill_(5.0);
  }
  using Body = ShardReplicas<std::shared_ptr<Net>>::BodyGradients;
  replicas.run_shards(
      threads,
      [&](int s) {
        for (auto& p : replicas.module(s)->parameters())
          EXPECT_EQ(p.grad().min().item<double>(), 5.0) << "a written body's gradient is not zeroed";
        zero_gradients(replicas.module(s)->parameters());
        shard_loss(s);
      },
      Body::kWritten);
  master_gradient_is(serial, "run_shards, a body that writes");
  // Threads for another number of shards are refused before anything runs.
  ShardThreads two(2);
  EXPECT_THROW(replicas.run_shards(two, shard_loss), Error);
  // A parameter no shard gave a gradient this step gets a zero one, as zero_grad would have
  // left it.
  replicas.run_shards(threads, [&](int s) {
    const auto [begin, end] = shard_bounds(10, s, 3);
    replicas.module(s)->a->forward(x.slice(0, begin, end)).sum().backward();  // b untouched
  });
  EXPECT_EQ(master->b->bias.grad().abs().max().item<double>(), 0.0);
  EXPECT_GT(master->a->bias.grad().abs().max().item<double>(), 0.0);
  // requires_grad follows the master (a frozen part stays frozen in every shard).
  master->a->weight.set_requires_grad(false);
  replicas.link();
  EXPECT_FALSE(replicas.module(2)->a->weight.requires_grad());
}

TEST(ShardReplicas, OneShardRunsOnTheMasterAndStartsEachStepFromZero) {
  torch::manual_seed(4);
  auto master = std::make_shared<Net>();
  const torch::Tensor x = torch::randn({6, 4}), y = torch::randn({6, 1});
  ShardReplicas<std::shared_ptr<Net>> replicas(master, 1, [] { return std::make_shared<Net>(); });
  EXPECT_EQ(replicas.shards(), 1);
  EXPECT_EQ(replicas.module(0).get(), master.get());
  ShardThreads threads(1);
  const auto loss = [&](int) { torch::nn::functional::mse_loss(master->forward(x), y).backward(); };
  replicas.run_shards(threads, loss);
  std::vector<torch::Tensor> first;
  for (auto& p : master->parameters()) first.push_back(p.grad().clone());
  replicas.run_shards(threads, loss);  // the same gradient, not twice it
  size_t i = 0;
  for (auto& p : master->parameters()) {
    EXPECT_TRUE(torch::equal(p.grad(), first[i]));
    EXPECT_GT(first[i].abs().max().item<double>(), 1e-4);
    ++i;
  }
}

}  // namespace
}  // namespace pace::nn

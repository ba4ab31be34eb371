// Labelling throughput of the torch-free part of `pace credit label`: eq (10) per episode and
// the task-wise conditions with protection, in frames per second.
#include <benchmark/benchmark.h>

#include <random>
#include <string>
#include <vector>

#include "credit/credit_labels.h"
#include "eval/statistics.h"

namespace {

std::vector<pace::EpisodeCredit> make_episodes(int episodes, int length, int tasks) {
  std::mt19937 rng(1);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<pace::EpisodeCredit> out;
  for (int e = 0; e < episodes; ++e) {
    pace::EpisodeCredit episode;
    episode.name = "demo_" + std::to_string(e);
    episode.info.task_id = e % tasks;
    episode.info.success = e % 3 != 0;
    episode.info.source = e < tasks ? pace::EpisodeSource::kDemo : pace::EpisodeSource::kRollout;
    episode.credit.resize(static_cast<size_t>(length));
    for (auto& s : episode.credit) s = noise(rng);
    out.push_back(std::move(episode));
  }
  return out;
}

void BM_CreditScores(benchmark::State& state) {
  const int length = static_cast<int>(state.range(0));
  std::vector<double> cost_hat(static_cast<size_t>(length));
  for (int t = 0; t < length; ++t) cost_hat[static_cast<size_t>(t)] = length - t + 0.5 * (t % 7);
  for (auto _ : state) benchmark::DoNotOptimize(pace::credit_scores(cost_hat, false, 520.0, 0.99, 10));
  state.SetItemsProcessed(state.iterations() * length);  // frames
}
BENCHMARK(BM_CreditScores)->Arg(300)->Arg(3000);

void BM_AssignConditions(benchmark::State& state) {
  const auto episodes = make_episodes(static_cast<int>(state.range(0)), 300, 10);
  for (auto _ : state) benchmark::DoNotOptimize(pace::assign_conditions(episodes, {}));
  state.SetItemsProcessed(state.iterations() * state.range(0) * 300);  // frames
}
BENCHMARK(BM_AssignConditions)->Arg(100)->Arg(1000);

void BM_SignFlip(benchmark::State& state) {
  std::vector<double> a(static_cast<size_t>(state.range(0))), b(a.size(), 0.0);
  for (size_t i = 0; i < a.size(); ++i) a[i] = 0.01 * static_cast<double>(i % 5) - 0.015;
  for (auto _ : state) benchmark::DoNotOptimize(pace::sign_flip_test(a, b));
}
BENCHMARK(BM_SignFlip)->Arg(10)->Arg(20)->Arg(30);

void BM_Wilcoxon(benchmark::State& state) {
  std::vector<double> a(static_cast<size_t>(state.range(0))), b(a.size(), 0.0);
  for (size_t i = 0; i < a.size(); ++i) a[i] = static_cast<double>(i % 9) - 3.5;
  for (auto _ : state) benchmark::DoNotOptimize(pace::wilcoxon_signed_rank(a, b));
}
BENCHMARK(BM_Wilcoxon)->Arg(10)->Arg(100);

}  // namespace

BENCHMARK_MAIN();

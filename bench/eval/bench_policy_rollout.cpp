// Rollout throughput of `pace policy eval` on state observations: control steps per second of
// evaluate_rollouts with a trained flow policy of the default architecture (10 x 7 chunks,
// 10 Euler steps, replanning every 5 steps) on 8 environments, against the scripted expert on
// the same collect path (the simulator's share of the cost).
// Run: ./bench/eval/bench_policy_rollout   (args: simulation threads, LibTorch threads)
#include <benchmark/benchmark.h>

#include <filesystem>
#include <memory>

#include "data/episode_store.h"
#include "data/labels_store.h"
#include "eval/policy_action_source.h"
#include "eval/rollout_evaluation.h"
#include "nn/torch_runtime.h"
#include "policy/policy.h"
#include "sim/action_source.h"
#include "sim/collect.h"

namespace pace::eval {
namespace {

constexpr int64_t kTask = 3;  // stove_pot
constexpr int64_t kTrials = 8;

sim::ActionSourceFactory expert_factory() {
  return [](const std::vector<const sim::Env*>& envs) {
    return std::make_unique<sim::ExpertActionSource>(envs, sim::ExpertSettings{});
  };
}

// The default architecture trained briefly on expert demos: throughput does not depend on
// how well it acts, only episode lengths do (a failing policy runs to the step limit).
// kPrcfg trains the positive branch too (conditions cycling over the frames), so PR-CFG
// guidance evaluates two branches per Euler step in one batched pass.
std::shared_ptr<const Policy> bench_policy(PolicyObjective objective) {
  static Dataset demos = [] {
    const std::string path = (std::filesystem::temp_directory_path() / "pace_bench_rollout_demos.h5").string();
    sim::CollectOptions options;
    options.task_ids = {kTask};
    options.episodes_per_task = 4;
    options.num_threads = 2;
    EpisodeWriter writer = EpisodeWriter::create(path, sim::sim_env_args(options.env));
    sim::collect_episodes(options, expert_factory(), [&](const Episode& e) { writer.add(e); });
    writer.commit();
    Dataset d = load_dataset(path);
    std::filesystem::remove(path);
    return d;
  }();
  PolicyConfig config;  // defaults: 64-wide encoder, 2 x 256 MLP, chunk 10, K = 10, replan 5
  config.objective = objective;
  config.steps = 50;
  config.batch_size = 64;
  set_torch_threads(1);
  if (objective == PolicyObjective::kSft) {
    return std::make_shared<const Policy>(Policy::train(demos, policy_train_request(config, "demos")));
  }
  LabelsFile labels;
  for (const Episode& e : demos.episodes) {
    std::vector<int16_t> c(static_cast<size_t>(e.length()));
    for (size_t t = 0; t < c.size(); ++t) c[t] = static_cast<int16_t>(t % 3);
    labels.episodes[e.info.name].ints["condition"] = c;
  }
  return std::make_shared<const Policy>(Policy::train(demos, policy_train_request(config, "demos", "labels"), &labels));
}

void run(benchmark::State& state, const sim::ActionSourceFactory& factory) {
  RolloutEvalOptions options;
  options.task_ids = {kTask};
  options.trials_per_task = kTrials;
  options.num_envs = 8;
  options.num_threads = static_cast<size_t>(state.range(0));
  set_torch_threads(static_cast<int>(state.range(1)));
  int64_t steps = 0;
  for (auto _ : state) {
    EvalResult r = evaluate_rollouts(options, factory);
    steps += r.control_steps;
    state.counters["success_rate"] = r.success_rate;
  }
  set_torch_threads(1);
  state.counters["control_steps_per_s"] = benchmark::Counter(static_cast<double>(steps), benchmark::Counter::kIsRate);
  state.counters["steps_per_iter"] = static_cast<double>(steps) / static_cast<double>(state.iterations());
}

void BM_PolicyRollout(benchmark::State& state) {
  static auto policy = bench_policy(PolicyObjective::kSft);
  run(state, make_policy_action_source_factory(policy, GuidanceRule{}));
}
BENCHMARK(BM_PolicyRollout)->Args({1, 1})->Args({2, 1})->Args({2, 2})->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_PolicyRolloutPrcfgGuided(benchmark::State& state) {
  static auto policy = bench_policy(PolicyObjective::kPrcfg);
  GuidanceRule rule;
  rule.kind = GuidanceKind::kPositive;
  run(state, make_policy_action_source_factory(policy, rule));
}
BENCHMARK(BM_PolicyRolloutPrcfgGuided)->Args({1, 1})->Args({2, 1})->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ExpertRollout(benchmark::State& state) { run(state, expert_factory()); }
BENCHMARK(BM_ExpertRollout)->Args({1, 1})->Args({2, 1})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace pace::eval

BENCHMARK_MAIN();

// Cost of `pace credit eval`: Monte-Carlo value estimates per second (one estimate = N
// continuations from a restored frame, each replaying the recorded prefix and then running to
// success or the step limit), with the scripted expert (the simulator's share) and with a
// flow policy of the default architecture on the same frames, 8 environments.
// Run: ./bench/eval/bench_credit_eval   (args: simulation threads, rollouts N)
#include <benchmark/benchmark.h>

#include <filesystem>
#include <memory>

#include "data/episode_store.h"
#include "eval/credit_eval.h"
#include "eval/policy_action_source.h"
#include "nn/torch_runtime.h"
#include "policy/policy.h"
#include "sim/action_source.h"
#include "sim/collect.h"
#include "targets/target_labels.h"

namespace pace::eval {
namespace {

constexpr int64_t kTask = 3;  // stove_pot

sim::ActionSourceFactory expert_factory() {
  return [](const std::vector<const sim::Env*>& envs) {
    sim::ExpertSettings settings;
    settings.noise = 1.0;
    return std::make_unique<sim::ExpertActionSource>(envs, settings);
  };
}

// Two noisy expert episodes of stove_pot, and the default policy trained briefly on them.
struct Fixture {
  std::string path;
  std::unique_ptr<EpisodeReader> reader;
  RemainingCostModel model;
  std::shared_ptr<const Policy> policy;
};
Fixture& fixture() {
  static Fixture f = [] {
    Fixture out;
    out.path = (std::filesystem::temp_directory_path() / "pace_bench_credit_eval.h5").string();
    sim::CollectOptions options;
    options.task_ids = {kTask};
    options.episodes_per_task = 2;
    options.seed = 5;
    options.num_threads = 2;
    EpisodeWriter writer = EpisodeWriter::create(out.path, sim::sim_env_args(options.env));
    sim::collect_episodes(options, expert_factory(), [&](const Episode& e) { writer.add(e); });
    writer.commit();
    out.reader = std::make_unique<EpisodeReader>(out.path);
    out.model = RemainingCostModel::fit(out.reader->episodes(), {});
    PolicyConfig config;  // defaults: chunk 10, K = 10 Euler steps, replan every 5
    config.steps = 50;
    config.batch_size = 64;
    set_torch_threads(1);
    out.policy =
        std::make_shared<const Policy>(Policy::train(load_dataset(out.path), policy_train_request(config, "demos")));
    return out;
  }();
  return f;
}

void run(benchmark::State& state, bool with_policy) {
  Fixture& f = fixture();
  CreditEvalSources sources;
  const RemainingCostModel* model = &f.model;
  sources.costs = [model](const Episode& e) {
    std::vector<double> y = model->targets(e.info);
    return FrameCosts{y, y, {}};
  };
  sources.cost_model = model;
  sources.policy =
      with_policy ? make_policy_action_source_factory(f.policy, f.policy->config().guidance) : expert_factory();
  sources.read.images = false;
  CreditEvalOptions options;
  options.frames_per_episode = 2;  // 2 x 8 estimates per run: keeps `make bench` under 5 minutes
  options.rollouts = state.range(1);
  options.num_threads = static_cast<size_t>(state.range(0));
  int64_t values = 0, steps = 0, replayed = 0;
  for (auto _ : state) {
    CreditEvalResult r = evaluate_credit(*f.reader, sources, options);
    values += r.value_frames;
    steps += r.control_steps;
    replayed += r.replayed_steps;
  }
  state.counters["value_estimates_per_s"] =
      benchmark::Counter(static_cast<double>(values), benchmark::Counter::kIsRate);
  state.counters["continuations_per_s"] =
      benchmark::Counter(static_cast<double>(values * options.rollouts), benchmark::Counter::kIsRate);
  state.counters["steps_per_s"] = benchmark::Counter(static_cast<double>(steps), benchmark::Counter::kIsRate);
  state.counters["replayed_per_s"] = benchmark::Counter(static_cast<double>(replayed), benchmark::Counter::kIsRate);
}

void BM_CreditEvalExpert(benchmark::State& state) { run(state, false); }
void BM_CreditEvalPolicy(benchmark::State& state) { run(state, true); }
BENCHMARK(BM_CreditEvalExpert)->Args({1, 8})->Args({2, 8})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CreditEvalPolicy)->Args({1, 8})->Args({2, 8})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace pace::eval

BENCHMARK_MAIN();

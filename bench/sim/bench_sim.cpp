// The embedded benchmark's speed: control steps per second with state observations against
// raw mj_step of the same model at the same substeps, renders per second, VecEnv scaling.
// Run: ./bench/sim/bench_sim   (one control step = 25 physics substeps = 50 ms sim time)
#include <benchmark/benchmark.h>

#include <cmath>

#include "sim/env.h"
#include "sim/geometry.h"
#include "sim/tasks/tasks.h"
#include "sim/vec_env.h"

namespace pace::sim {
namespace {

constexpr int64_t kTask = 0;  // basket_red_blue: three objects on the table

// A slow circle with the gripper opening and closing: contact-free most of the time, like
// the travel segments of a demonstration.
std::vector<float> probe_action(int64_t t) {
  const float s = static_cast<float>(t) * 0.1f;
  return {0.01f * std::cos(s), 0.01f * std::sin(s), 0.0f, 0, 0, 0, std::sin(0.3f * s) > 0 ? 1.0f : -1.0f};
}

void BM_EnvStepState(benchmark::State& state) {
  Env env(make_task(kTask), kTask);
  int64_t t = 0;
  for (auto _ : state) {
    if (++t % 200 == 0) env.reset(t / 200);
    benchmark::DoNotOptimize(env.step(probe_action(t)));
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["steps_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_EnvStepState)->Unit(benchmark::kMicrosecond);

void BM_RawMjStep(benchmark::State& state) {
  // The same compiled model, driven by writing ctrl and mocap directly.
  Env env(make_task(kTask), kTask);
  const mjModel* m = env.model();
  mjData* d = env.data();
  int64_t t = 0;
  for (auto _ : state) {
    if (++t % 200 == 0) env.reset(t / 200);
    auto a = probe_action(t);
    for (int i = 0; i < 3; ++i) d->mocap_pos[i] += a[static_cast<size_t>(i)];
    for (int i = 0; i < m->nu; ++i) d->ctrl[i] = a[6] > 0 ? 0.0 : geom::kFingerOpen_m;
    for (int s = 0; s < geom::kSubsteps; ++s) mj_step(m, d);
  }
  state.counters["steps_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_RawMjStep)->Unit(benchmark::kMicrosecond);

void BM_Render(benchmark::State& state) {
  Env env(make_task(kTask), kTask);
  const int size = static_cast<int>(state.range(0));
  std::vector<uint8_t> rgb;
  for (auto _ : state) {
    env.render("agentview", size, rgb);
    benchmark::DoNotOptimize(rgb.data());
  }
  state.counters["renders_per_s"] = benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_Render)->Arg(64)->Arg(128)->Unit(benchmark::kMillisecond);

void BM_VecEnvStep(benchmark::State& state) {
  const size_t threads = static_cast<size_t>(state.range(0));
  constexpr size_t kEnvs = 4;
  auto task = make_task(kTask);
  std::vector<std::unique_ptr<Env>> envs;
  for (size_t i = 0; i < kEnvs; ++i) envs.push_back(std::make_unique<Env>(task, kTask));
  VecEnv vec(std::move(envs), threads);
  std::vector<float> actions(kEnvs * kActionSize);
  std::vector<bool> active(kEnvs, true);
  std::vector<StepResult> results;
  int64_t t = 0;
  for (auto _ : state) {
    ++t;
    for (size_t i = 0; i < kEnvs; ++i) {
      auto a = probe_action(t + static_cast<int64_t>(i) * 7);
      std::copy(a.begin(), a.end(), actions.begin() + static_cast<long>(i * kActionSize));
    }
    vec.step(actions, active, results);
  }
  state.counters["env_steps_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations() * kEnvs), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_VecEnvStep)->Arg(1)->Arg(2)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
}  // namespace pace::sim

BENCHMARK_MAIN();

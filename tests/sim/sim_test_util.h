#pragma once
// Shared fixture bits for the sim tests: run the noiseless expert on one initial state.
#include <cstdint>
#include <vector>

#include "sim/env.h"
#include "sim/expert.h"
#include "sim/tasks/tasks.h"

namespace pace::sim::testing {

struct ExpertRun {
  bool success = false;
  int64_t steps = 0;
  std::vector<int> phases;  // phase after every step
};

inline ExpertRun run_expert(Env& env, int64_t init_state, double noise = 0.0, uint64_t seed = 1) {
  env.reset(init_state);
  ExpertSettings settings;
  settings.noise = noise;
  auto expert = env.task().make_expert(settings, seed);
  ExpertRun run;
  run.phases.push_back(env.phase());
  while (!env.done()) {
    auto result = env.step(expert->act(env.world(), env.phase()));
    run.phases.push_back(result.phase);
  }
  run.success = env.success();
  run.steps = env.steps();
  return run;
}

}  // namespace pace::sim::testing

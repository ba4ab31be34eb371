#pragma once
// Continuation rollouts: episodes that start from a frame of a recorded episode instead of an
// initial state. Each start is restored exactly (Env::restore: reset to the recorded initial
// state, replay the recorded actions) and then run by an ActionSource to success or the step
// limit, which counts from the recorded episode's start. The Monte-Carlo value of a frame
// (`pace credit eval`) is the mean remaining cost over such continuations.
//
//   std::vector<ContinuationStart> starts = {{init_state, episode.actions.row(0), t, seed, nullptr}};
//   auto outcomes = run_continuations(task_id, env_options, starts, factory, {8, 0});
#include <cstdint>
#include <string>
#include <vector>

#include "sim/collect.h"
#include "sim/env.h"

namespace pace {
class ProgressBar;
}

namespace pace::sim {

struct ContinuationStart {
  int64_t init_state = -1;
  const float* actions = nullptr;  // the recorded actions [frame * kActionSize]; outlive the run
  int64_t frame = 0;               // restore the state before action `frame` is applied
  uint64_t seed = 0;               // the continuation's own seed (EpisodeStart::seed)
  // Optional: the recorded obs/state at `frame` ([kStateSize]); the restored observation must
  // equal it bit for bit, else a pace::Error (the store does not come from this simulator).
  const float* expected_state = nullptr;
  std::string episode;  // the recorded episode's name, for errors
};

struct ContinuationOutcome {
  int64_t steps = 0;  // control steps taken after the restored frame
  bool success = false;
  int64_t end_step = 0;  // frame + steps: the episode's length as the continuation ended it
};

struct ContinuationOptions {
  size_t num_envs = 8;     // environments; fixed, so that batched sources see the same batches
  size_t num_threads = 0;  // 0: min(num_envs, cores); results do not depend on it
};

// Runs every start of one task, `num_envs` at a time, on a VecEnv; outcomes in `starts` order.
// Slots take the next start in order as they free up, in lockstep, so results are independent
// of the number of threads. `progress`, when given, advances once per finished continuation.
std::vector<ContinuationOutcome> run_continuations(int64_t task_id, const EnvOptions& env,
                                                   const std::vector<ContinuationStart>& starts,
                                                   const ActionSourceFactory& make_source,
                                                   const ContinuationOptions& options = {},
                                                   ProgressBar* progress = nullptr);

}  // namespace pace::sim

#include "sim/continuation.h"

#include <algorithm>
#include <cstring>
#include <thread>

#include "core/error.h"
#include "core/progress.h"
#include "sim/tasks/tasks.h"
#include "sim/vec_env.h"

namespace pace::sim {

namespace {

void check_restored(const Env& env, const ContinuationStart& start) {
  if (!start.expected_state) return;
  const std::vector<float>& state = env.observation().state;
  if (state.size() != static_cast<size_t>(kStateSize)) {
    throw Error("a continuation with an expected state needs environments that observe the state");
  }
  // Bitwise, not within a tolerance: the simulator is deterministic, so any difference means
  // the episode was not recorded by this benchmark (or by another version of it).
  if (std::memcmp(state.data(), start.expected_state, state.size() * sizeof(float)) != 0) {
    size_t i = 0;
    while (i < state.size() && std::memcmp(&state[i], &start.expected_state[i], sizeof(float)) == 0) ++i;
    throw Error("replaying the recorded actions from init state " + std::to_string(start.init_state) +
                    " does not reproduce the recorded obs/state at frame " + std::to_string(start.frame) + " (value " +
                    std::to_string(i) + ": " + std::to_string(start.expected_state[i]) + " recorded, " +
                    std::to_string(state[i]) + " replayed): the episode was not collected by this simulator",
                {"", start.episode, "obs/state"});
  }
}

}  // namespace

std::vector<ContinuationOutcome> run_continuations(int64_t task_id, const EnvOptions& env_options,
                                                   const std::vector<ContinuationStart>& starts,
                                                   const ActionSourceFactory& make_source,
                                                   const ContinuationOptions& options, ProgressBar* progress) {
  std::vector<ContinuationOutcome> outcomes(starts.size());
  if (starts.empty()) return outcomes;
  if (options.num_envs == 0) throw Error("continuations need at least one environment");
  for (const ContinuationStart& s : starts) {
    if (s.init_state < 0)
      throw Error("a continuation needs the episode's init state, got " + std::to_string(s.init_state));
    if (s.frame < 0) throw Error("a continuation's frame must be >= 0, got " + std::to_string(s.frame));
    if (s.frame > 0 && !s.actions)
      throw Error("a continuation from frame " + std::to_string(s.frame) + " needs actions");
  }
  auto task = make_task(task_id);
  const size_t num_envs = std::min(options.num_envs, starts.size());
  const size_t hw = std::max<size_t>(1, std::thread::hardware_concurrency());
  const size_t threads = std::min(options.num_threads > 0 ? options.num_threads : hw, num_envs);
  std::vector<std::unique_ptr<Env>> envs;
  for (size_t i = 0; i < num_envs; ++i) envs.push_back(std::make_unique<Env>(task, task_id, env_options));
  VecEnv vec(std::move(envs), threads);
  std::vector<const Env*> env_ptrs;
  for (size_t i = 0; i < vec.size(); ++i) env_ptrs.push_back(&vec.env(i));
  std::unique_ptr<ActionSource> source = make_source(env_ptrs);
  if (!source) throw Error("the action source factory returned nothing");

  std::vector<int64_t> slot_start(vec.size(), -1);  // index into starts, -1 free
  size_t next_start = 0, finished = 0;
  auto start_continuations = [&]() {
    std::vector<size_t> slots;
    std::vector<int64_t> inits, frames;
    std::vector<const float*> actions;
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_start[s] >= 0 || next_start >= starts.size()) continue;
      slot_start[s] = static_cast<int64_t>(next_start);
      const ContinuationStart& c = starts[next_start++];
      slots.push_back(s);
      inits.push_back(c.init_state);
      actions.push_back(c.actions);
      frames.push_back(c.frame);
    }
    try {
      vec.restore(slots, inits, actions, frames);
    } catch (const Error& e) {
      std::string episodes;  // restored together: name them all
      for (size_t s : slots)
        episodes += (episodes.empty() ? "" : ",") + starts[static_cast<size_t>(slot_start[s])].episode;
      throw Error(e.message(), {"", episodes, "actions"});
    }
    for (size_t s : slots) {
      const ContinuationStart& c = starts[static_cast<size_t>(slot_start[s])];
      check_restored(vec.env(s), c);
      source->begin_episode(s, {task_id, task->name(), task->instruction(), c.init_state, c.seed});
    }
  };
  auto finish_done = [&]() {
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_start[s] < 0 || !vec.env(s).done()) continue;
      const ContinuationStart& c = starts[static_cast<size_t>(slot_start[s])];
      ContinuationOutcome& o = outcomes[static_cast<size_t>(slot_start[s])];
      o.end_step = vec.env(s).steps();
      o.steps = o.end_step - c.frame;
      o.success = vec.env(s).success();
      slot_start[s] = -1;
      ++finished;
      if (progress) progress->advance();
    }
  };
  std::vector<float> batch_actions, all_actions(vec.size() * kActionSize, 0.0f);
  std::vector<StepResult> results;
  while (finished < starts.size()) {
    start_continuations();
    finish_done();  // a frame restored onto success or the step limit has nothing left to run
    std::vector<size_t> slots;
    std::vector<const Observation*> observations;
    std::vector<bool> active(vec.size(), false);
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_start[s] < 0) continue;
      slots.push_back(s);
      observations.push_back(&vec.env(s).observation());
      active[s] = true;
    }
    if (slots.empty()) continue;
    source->act(slots, observations, batch_actions);
    if (batch_actions.size() != slots.size() * kActionSize) {
      throw Error("the action source returned " + std::to_string(batch_actions.size()) + " values for " +
                  std::to_string(slots.size()) + " environments");
    }
    for (size_t i = 0; i < slots.size(); ++i) {
      std::copy_n(batch_actions.begin() + static_cast<long>(i * kActionSize), kActionSize,
                  all_actions.begin() + static_cast<long>(slots[i] * kActionSize));
    }
    vec.step(all_actions, active, results);
    finish_done();
  }
  return outcomes;
}

}  // namespace pace::sim

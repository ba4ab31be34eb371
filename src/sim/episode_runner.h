#pragma once
// The one episode runner: hands episodes to the slots of a VecEnv, steps them in batches with
// an ActionSource, and returns them finished, in job order. Every client is a list of jobs:
//   - collection and evaluation: jobs that start from an initial state, recorded;
//   - Monte-Carlo continuations (`pace credit eval`): jobs that start from a frame of a
//     recorded episode, restored exactly (Env::restore: reset, replay the recorded actions),
//     run to success or the step limit (which counts from the recorded episode's start).
// Slots take the next job in order as they free up, in lockstep, so what a job returns does
// not depend on the number of threads (a batched source sees the same batches).
// Restored jobs of the same frame of the same recording (init state, actions, frame) replay it
// once: the first is replayed and saved (EnvSnapshot), the others start from the copy, which
// continues bitwise as a replay would; the last num_envs such frames are kept.
//
//   std::vector<EpisodeJob> jobs = {EpisodeJob::restored(init_state, episode.actions.row(0), t, seed)};
//   std::vector<EpisodeOutcome> outcomes = run_episode_outcomes(task_id, env_options, jobs, factory, {8, 0});
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "data/episode.h"
#include "sim/action_source.h"
#include "sim/env.h"

namespace pace::sim {

// One episode to run.
struct EpisodeJob {
  int64_t init_state = -1;
  uint64_t seed = 0;               // the episode's own seed (EpisodeStart::seed)
  const float* actions = nullptr;  // restored jobs: the recorded actions [frame * kActionSize]; outlive the run
  int64_t frame = 0;               // 0: start from the initial state; > 0: restore the state before action `frame`
  // Optional: the recorded obs/state at `frame` ([kStateSize]); the restored observation must
  // equal it bit for bit, else a pace::Error (the store does not come from this simulator).
  const float* expected_state = nullptr;
  std::string episode;  // the recorded episode's name, for errors

  static EpisodeJob from_init_state(int64_t init_state, uint64_t seed) {
    EpisodeJob job;
    job.init_state = init_state;
    job.seed = seed;
    return job;
  }
  static EpisodeJob restored(int64_t init_state, const float* actions, int64_t frame, uint64_t seed,
                             const float* expected_state = nullptr, std::string episode = "") {
    return {init_state, seed, actions, frame, expected_state, std::move(episode)};
  }
};

struct EpisodeOutcome {
  int64_t steps = 0;  // control steps taken after the job's start frame
  bool success = false;
  int64_t end_step = 0;  // frame + steps: the episode's length as the job ended it
};

struct FinishedEpisode {
  size_t job = 0;  // index into the jobs
  EpisodeOutcome outcome;
  Episode episode;  // the recorded frames (from the job's start frame on) when RunnerOptions::record
};

// What a run cost the simulator before its episodes' own steps.
struct RunnerStats {
  int64_t replayed_steps = 0;  // steps replayed to restore frames
  int64_t replays = 0;         // restored jobs started by replaying
  int64_t copies = 0;          // restored jobs started from another's snapshot
};

struct RunnerOptions {
  size_t num_envs = 8;     // environments; fixed, so that batched sources see the same batches
  size_t num_threads = 0;  // 0: min(num_envs, cores); results do not depend on it
  bool record = false;     // record every frame into FinishedEpisode::episode
};

// Builds the action source for one task's VecEnv (envs[slot] stays valid while it runs).
using ActionSourceFactory = std::function<std::unique_ptr<ActionSource>(const std::vector<const Env*>& envs)>;

// Runs every job of one task, `num_envs` at a time (at most one per job), and hands each
// finished one to `sink` in job order. Bad jobs (no init state, a negative frame, a restored
// frame without actions) are one pace::Error before any environment is built.
RunnerStats run_episodes(int64_t task_id, const EnvOptions& env, const std::vector<EpisodeJob>& jobs,
                         const ActionSourceFactory& make_source, const RunnerOptions& options,
                         const std::function<void(FinishedEpisode&&)>& sink);

// run_episodes without recording: the outcomes, in job order.
std::vector<EpisodeOutcome> run_episode_outcomes(int64_t task_id, const EnvOptions& env,
                                                 const std::vector<EpisodeJob>& jobs,
                                                 const ActionSourceFactory& make_source, RunnerOptions options,
                                                 const std::function<void()>& on_finished = {},
                                                 RunnerStats* stats = nullptr);

}  // namespace pace::sim

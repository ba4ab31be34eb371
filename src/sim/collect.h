#pragma once
// Collection: every task's episodes from consecutive initial states, run by the episode runner
// (sim/episode_runner.h) with recording on, handed over as pace::Episode records (phase from
// the task's predicates, progress from pace::progress_labels, progress_external from the
// task's privileged estimate).
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "data/episode.h"
#include "sim/action_source.h"
#include "sim/env.h"
#include "sim/episode_runner.h"

namespace pace {
class EpisodeWriter;
class ProgressBar;
}  // namespace pace

namespace pace::sim {

class RolloutFilmer;

struct CollectOptions {
  std::vector<int64_t> task_ids;
  int64_t episodes_per_task = 10;
  int64_t first_init_state = 0;  // episode e of a task starts from init state first + e
  uint64_t seed = 0;             // each episode's seed is derived from (seed, task, episode)
  EnvOptions env;                // which observations to record
  size_t num_envs = 0;           // environments per task, 0: as many as threads
  size_t num_threads = 0;        // 0: all cores
};

struct CollectSummary {
  int64_t episodes = 0;
  int64_t successes = 0;
  int64_t frames = 0;
  std::vector<int64_t> task_successes;  // per entry of CollectOptions::task_ids
};

// Episode seed for (seed, task, episode): the same numbers always give the same episode.
uint64_t episode_seed(uint64_t seed, int64_t task_id, int64_t episode);

// Runs all episodes and hands each finished one to `sink` in a fixed order (task by task,
// episode by episode), independent of the number of threads.
CollectSummary collect_episodes(const CollectOptions& options, const ActionSourceFactory& make_source,
                                const std::function<void(const Episode&)>& sink, ProgressBar* progress = nullptr);

// The JSON kept in data/env_args of a store written by collect.
std::string sim_env_args(const EnvOptions& options);

// collect_episodes into a new store at `path` (written atomically after the last episode),
// every episode stamped with `round`. `pace sim collect` and the loop's collection steps.
// With a filmer, every episode is also offered to it (sim/rollout_video.h); the caller
// writes the videos.
CollectSummary collect_to_store(const std::string& path, const CollectOptions& options,
                                const ActionSourceFactory& make_source, int64_t round, ProgressBar* progress = nullptr,
                                RolloutFilmer* filmer = nullptr);

// The scripted expert (source demo) for collect_episodes.
ActionSourceFactory expert_factory(const ExpertSettings& settings);

// Environments per task for a learned policy. A policy samples the chunks of all slots that
// replan together with one seed, so the batch composition (set by the number of envs) must be
// fixed rather than tied to the thread count: min(episodes_per_task, kPolicyBatchEnvs).
inline constexpr size_t kPolicyBatchEnvs = 8;
size_t policy_batch_envs(int64_t episodes_per_task);

}  // namespace pace::sim

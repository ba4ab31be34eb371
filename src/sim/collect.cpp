#include "sim/collect.h"

#include <algorithm>
#include <nlohmann/json.hpp>
#include <thread>

#include "core/error.h"
#include "core/progress.h"
#include "core/rng.h"
#include "data/episode_store.h"
#include "sim/geometry.h"
#include "sim/rollout_video.h"
#include "sim/tasks/tasks.h"

namespace pace::sim {

uint64_t episode_seed(uint64_t seed, int64_t task_id, int64_t episode) {
  // Kept below 2^63 so that it survives the store's int64 attribute.
  return Rng(seed).split((static_cast<uint64_t>(task_id) << 40) ^ static_cast<uint64_t>(episode)).seed() >> 1;
}

std::string sim_env_args(const EnvOptions& options) {
  nlohmann::json j;
  j["env_name"] = "pace_sim";
  j["type"] = "pace_sim";
  j["env_kwargs"] = {{"control_freq_hz", 1.0 / (geom::kTimestep_s * geom::kSubsteps)},
                     {"substeps", geom::kSubsteps},
                     {"timestep_s", geom::kTimestep_s},
                     {"state", options.state},
                     {"agentview_rgb", options.agentview_rgb},
                     {"eye_in_hand_rgb", options.eye_in_hand_rgb},
                     {"image_size", options.image_size}};
  return j.dump();
}

CollectSummary collect_episodes(const CollectOptions& options, const ActionSourceFactory& make_source,
                                const std::function<void(const Episode&)>& sink, ProgressBar* progress) {
  if (options.episodes_per_task <= 0) throw Error("episodes per task must be positive");
  if (options.first_init_state < 0) throw Error("first init state must be >= 0");
  if (options.task_ids.empty()) throw Error("no task to collect");
  const size_t hw = std::max<size_t>(1, std::thread::hardware_concurrency());
  RunnerOptions runner;
  runner.num_threads = options.num_threads > 0 ? options.num_threads : hw;
  runner.num_envs = options.num_envs > 0 ? options.num_envs : runner.num_threads;
  runner.record = true;
  CollectSummary summary;
  for (int64_t task_id : options.task_ids) {
    // Episode e of the task starts from init state first + e with its own seed.
    std::vector<EpisodeJob> jobs;
    for (int64_t e = 0; e < options.episodes_per_task; ++e) {
      jobs.push_back(EpisodeJob::from_init_state(options.first_init_state + e, episode_seed(options.seed, task_id, e)));
    }
    int64_t task_successes = 0;
    run_episodes(task_id, options.env, jobs, make_source, runner, [&](FinishedEpisode&& f) {
      // Counted as handed over, not as finished, so the bar's "success k/n" never has k > n.
      summary.frames += f.episode.length();
      task_successes += f.episode.info.success ? 1 : 0;
      sink(f.episode);
      ++summary.episodes;
      if (progress) {
        progress->set_postfix("success " + std::to_string(summary.successes + task_successes) + "/" +
                              std::to_string(summary.episodes));
        progress->advance();
      }
    });
    summary.successes += task_successes;
    summary.task_successes.push_back(task_successes);
  }
  return summary;
}

CollectSummary collect_to_store(const std::string& path, const CollectOptions& options,
                                const ActionSourceFactory& make_source, int64_t round, ProgressBar* progress,
                                RolloutFilmer* filmer) {
  EpisodeWriter writer = EpisodeWriter::create(path, sim_env_args(options.env));
  CollectSummary summary = collect_episodes(
      options, make_source,
      [&](const Episode& e) {
        Episode copy = e;
        copy.info.round = round;
        copy.info.name = writer.add(copy);
        if (filmer) filmer->offer(copy);
      },
      progress);
  writer.commit();
  return summary;
}

ActionSourceFactory expert_factory(const ExpertSettings& settings) {
  return
      [settings](const std::vector<const Env*>& envs) { return std::make_unique<ExpertActionSource>(envs, settings); };
}

size_t policy_batch_envs(int64_t episodes_per_task) {
  return std::min<size_t>(kPolicyBatchEnvs, static_cast<size_t>(std::max<int64_t>(episodes_per_task, 1)));
}

}  // namespace pace::sim

#include "eval/sharded_rollouts.h"

#include <filesystem>
#include <vector>

#include "core/error.h"
#include "data/episode_store.h"
#include "dist/process_group.h"

namespace pace::eval {

std::string collect_shard_path(const std::string& path, int rank, int world_size) {
  return path + ".rank" + std::to_string(rank) + "-of-" + std::to_string(world_size) + ".h5";
}

namespace {

// Videos come from one process: with a process group a filmer is refused before anything runs.
bool sharded(dist::ProcessGroup* group, const sim::RolloutFilmer* filmer) {
  if (group && filmer) {
    throw Error("--video is not available with several ranks: film with one process", {"", "", "--video"});
  }
  return group != nullptr;
}

// Rank 0 copies the shards of `path` in rank order into `path` (atomically) and removes them;
// ranks whose block of `num_tasks` tasks is empty wrote none.
void merge_shards(dist::ProcessGroup& group, const std::string& path, int64_t num_tasks, const std::string& env_args) {
  if (!group.is_root()) return;
  EpisodeWriter writer = EpisodeWriter::create(path, env_args);
  std::vector<std::string> shards;
  for (int r = 0; r < group.world_size(); ++r) {
    const auto [task_begin, task_end] = dist::shard_range(num_tasks, r, group.world_size());
    if (task_begin == task_end) continue;
    shards.push_back(collect_shard_path(path, r, group.world_size()));
    EpisodeReader reader(shards.back());
    for (const auto& info : reader.episodes()) writer.add(reader.read(info.name));
  }
  writer.commit();
  for (const auto& shard : shards) std::filesystem::remove(shard);
}

}  // namespace

sim::CollectSummary collect_to_store_sharded(dist::ProcessGroup* group, const std::string& path,
                                             const sim::CollectOptions& options,
                                             const sim::ActionSourceFactory& make_source, int64_t round,
                                             ProgressBar* progress, sim::RolloutFilmer* filmer) {
  if (!sharded(group, filmer)) return sim::collect_to_store(path, options, make_source, round, progress, filmer);
  if (options.task_ids.empty()) throw Error("no task to collect");
  const int world = group->world_size();
  const auto [first, end] = dist::shard_range(static_cast<int64_t>(options.task_ids.size()), group->rank(), world);
  sim::CollectOptions mine = options;
  mine.task_ids.assign(options.task_ids.begin() + first, options.task_ids.begin() + end);
  sim::CollectSummary local;
  if (!mine.task_ids.empty()) {
    local = sim::collect_to_store(collect_shard_path(path, group->rank(), world), mine, make_source, round, progress);
  }
  // Totals over ranks; a task's successes sit at its index in options.task_ids.
  std::vector<double> counts(3 + options.task_ids.size(), 0.0);
  counts[0] = static_cast<double>(local.episodes);
  counts[1] = static_cast<double>(local.successes);
  counts[2] = static_cast<double>(local.frames);
  for (size_t i = 0; i < local.task_successes.size(); ++i)
    counts[3 + static_cast<size_t>(first) + i] = static_cast<double>(local.task_successes[i]);
  // Every shard is complete once every rank got here; the blocks of tasks take the ranks
  // unequal times, so the wait is not bounded by the timeout (only a silent rank is).
  group->wait_for_all("the rollout collection");
  counts = group->all_reduce_sum(counts, "the rollout collection");
  sim::CollectSummary total;
  total.episodes = static_cast<int64_t>(counts[0]);
  total.successes = static_cast<int64_t>(counts[1]);
  total.frames = static_cast<int64_t>(counts[2]);
  for (size_t i = 0; i < options.task_ids.size(); ++i)
    total.task_successes.push_back(static_cast<int64_t>(counts[3 + i]));

  merge_shards(*group, path, static_cast<int64_t>(options.task_ids.size()), sim::sim_env_args(options.env));
  // The others return once the merged store exists, so whatever runs next can read it.
  group->wait_for_all("merging the rollout shards");
  return total;
}

EvalResult evaluate_rollouts_sharded(dist::ProcessGroup* group, const RolloutEvalOptions& options,
                                     const sim::ActionSourceFactory& factory, ProgressBar* progress,
                                     const std::string& record_path, sim::RolloutFilmer* filmer) {
  if (!sharded(group, filmer)) return evaluate_rollouts(options, factory, progress, record_path, filmer);
  if (options.task_ids.empty()) throw Error("no task to evaluate", {"", "", "tasks"});
  const int world = group->world_size();
  const int64_t num_tasks = static_cast<int64_t>(options.task_ids.size());
  const auto [first, end] = dist::shard_range(num_tasks, group->rank(), world);
  RolloutEvalOptions mine = options;
  mine.task_ids.assign(options.task_ids.begin() + first, options.task_ids.begin() + end);
  std::string local_json;
  if (!mine.task_ids.empty()) {
    const std::string shard = record_path.empty() ? "" : collect_shard_path(record_path, group->rank(), world);
    local_json = evaluate_rollouts(mine, factory, progress, shard).to_json();
  }
  // Every rank scores all trials the way one process does, from the trials of every rank.
  group->wait_for_all("the rollout evaluation");
  std::vector<EpisodeInfo> trials;
  for (const std::string& json : group->all_gather_bytes(local_json, "the rollout evaluation")) {
    if (json.empty()) continue;
    for (const TaskEvalResult& t : EvalResult::from_json(json).tasks) {
      for (size_t i = 0; i < t.success.size(); ++i) {
        EpisodeInfo info;
        info.task_id = t.task_id;
        info.task_name = t.task_name;
        info.init_state = t.init_states[i];
        info.success = t.success[i] != 0;
        info.num_samples = t.lengths[i];
        trials.push_back(std::move(info));
      }
    }
  }
  EvalResult result = score_episodes(options.task_ids, trials);
  result.seed = options.seed;
  result.first_init_state = options.first_init_state;
  if (!record_path.empty()) merge_shards(*group, record_path, num_tasks, sim::sim_env_args(options.env));
  group->wait_for_all("merging the rollout shards");
  return result;
}

}  // namespace pace::eval

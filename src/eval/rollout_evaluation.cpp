#include "eval/rollout_evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json_number.h"
#include "core/progress.h"
#include "data/episode_store.h"
#include "sim/rollout_video.h"
#include "sim/tasks/tasks.h"

namespace pace::eval {

namespace {

double number_or_nan(const nlohmann::json& j, const char* key) {
  const auto& v = j.at(key);
  return v.is_null() ? kNaN : v.get<double>();
}

}  // namespace

EvalResult score_episodes(const std::vector<int64_t>& task_ids, const std::vector<EpisodeInfo>& episodes) {
  if (task_ids.empty()) throw Error("no task to score");
  std::map<int64_t, std::vector<const EpisodeInfo*>> by_task;
  for (int64_t id : task_ids) {
    if (!by_task.emplace(id, std::vector<const EpisodeInfo*>{}).second) {
      throw Error("task " + std::to_string(id) + " is listed twice");
    }
  }
  for (const EpisodeInfo& e : episodes) {
    auto it = by_task.find(e.task_id);
    if (it == by_task.end()) {
      throw Error("episode of task " + std::to_string(e.task_id) + " which is not evaluated", {"", e.name, "task_id"});
    }
    it->second.push_back(&e);
  }
  EvalResult result;
  int64_t successful_steps = 0;
  double sr_sum = 0.0;
  for (int64_t id : task_ids) {
    std::vector<const EpisodeInfo*>& list = by_task.at(id);
    if (list.empty()) throw Error("task " + std::to_string(id) + " has no episodes to score");
    // Paired statistics compare trial i of two policies: order by init state, then seed.
    std::stable_sort(list.begin(), list.end(), [](const EpisodeInfo* a, const EpisodeInfo* b) {
      return a->init_state != b->init_state ? a->init_state < b->init_state : a->seed < b->seed;
    });
    TaskEvalResult t;
    t.task_id = id;
    t.task_name = list.front()->task_name;
    int64_t task_successful_steps = 0;
    for (const EpisodeInfo* e : list) {
      t.init_states.push_back(e->init_state);
      t.success.push_back(e->success ? 1 : 0);
      t.lengths.push_back(e->num_samples);
      result.control_steps += e->num_samples;
      if (e->success) {
        ++t.successes;
        task_successful_steps += e->num_samples;
      }
    }
    t.trials = static_cast<int64_t>(list.size());
    t.success_rate = static_cast<double>(t.successes) / static_cast<double>(t.trials);
    // AvgT: only successful episodes have a meaningful length (a failure runs to the limit).
    t.avg_t_steps =
        t.successes > 0 ? static_cast<double>(task_successful_steps) / static_cast<double>(t.successes) : kNaN;
    result.trials += t.trials;
    result.successes += t.successes;
    successful_steps += task_successful_steps;
    sr_sum += t.success_rate;
    result.tasks.push_back(std::move(t));
  }
  result.success_rate = sr_sum / static_cast<double>(result.tasks.size());
  result.avg_t_steps =
      result.successes > 0 ? static_cast<double>(successful_steps) / static_cast<double>(result.successes) : kNaN;
  return result;
}

EvalResult evaluate_rollouts(const RolloutEvalOptions& options, const sim::ActionSourceFactory& factory,
                             ProgressBar* progress, const std::string& record_path, sim::RolloutFilmer* filmer) {
  if (options.task_ids.empty()) throw Error("no task to evaluate", {"", "", "tasks"});
  if (options.trials_per_task <= 0) throw Error("trials per task must be positive", {"", "", "trials"});
  if (options.first_init_state < 0) throw Error("first init state must be >= 0", {"", "", "first_init_state"});
  for (int64_t id : options.task_ids) sim::make_task(id);  // unknown ids fail before any episode runs
  sim::CollectOptions collect;
  collect.task_ids = options.task_ids;
  collect.episodes_per_task = options.trials_per_task;
  collect.first_init_state = options.first_init_state;
  collect.seed = options.seed;
  collect.env = options.env;
  collect.num_threads = options.num_threads;
  collect.num_envs = options.num_envs > 0 ? options.num_envs : sim::policy_batch_envs(options.trials_per_task);

  std::unique_ptr<EpisodeWriter> writer;
  if (!record_path.empty()) {
    writer = std::make_unique<EpisodeWriter>(EpisodeWriter::create(record_path, sim::sim_env_args(options.env)));
  }
  std::vector<EpisodeInfo> infos;
  auto sink = [&](const Episode& episode) {
    EpisodeInfo info = episode.info;
    info.round = options.round;
    if (writer) {
      Episode copy = episode;
      copy.info.round = options.round;
      info.name = writer->add(copy);
    }
    if (filmer) {
      Episode copy = episode;
      copy.info.round = options.round;
      copy.info.name = info.name;
      filmer->offer(copy);
    }
    infos.push_back(std::move(info));
  };
  sim::collect_episodes(collect, factory, sink, progress);
  if (writer) writer->commit();
  EvalResult result = score_episodes(options.task_ids, infos);
  result.seed = options.seed;
  result.first_init_state = options.first_init_state;
  return result;
}

std::string EvalResult::to_json() const {
  nlohmann::json j;
  j["success_rate"] = success_rate;
  j["avg_t_steps"] = json_number(avg_t_steps);
  j["trials"] = trials;
  j["successes"] = successes;
  j["control_steps"] = control_steps;
  j["seed"] = seed;
  j["first_init_state"] = first_init_state;
  nlohmann::json list = nlohmann::json::array();
  for (const TaskEvalResult& t : tasks) {
    nlohmann::json tj;
    tj["task_id"] = t.task_id;
    tj["task_name"] = t.task_name;
    tj["trials"] = t.trials;
    tj["successes"] = t.successes;
    tj["success_rate"] = t.success_rate;
    tj["avg_t_steps"] = json_number(t.avg_t_steps);
    tj["init_states"] = t.init_states;
    std::vector<int> success(t.success.begin(), t.success.end());
    tj["success"] = success;
    tj["lengths"] = t.lengths;
    list.push_back(std::move(tj));
  }
  j["tasks"] = std::move(list);
  if (!method.empty()) j["method"] = method;
  if (training_seed >= 0) j["training_seed"] = training_seed;
  if (round >= 0) j["round"] = round;
  if (!objective.empty()) j["objective"] = objective;
  if (!guidance.empty()) j["guidance"] = guidance;
  return j.dump();
}

EvalResult EvalResult::from_json(const std::string& json, const std::string& file) {
  try {
    const nlohmann::json j = nlohmann::json::parse(json);
    EvalResult r;
    r.success_rate = j.at("success_rate").get<double>();
    r.avg_t_steps = number_or_nan(j, "avg_t_steps");
    r.trials = j.at("trials").get<int64_t>();
    r.successes = j.at("successes").get<int64_t>();
    r.control_steps = j.at("control_steps").get<int64_t>();
    r.seed = j.at("seed").get<uint64_t>();
    r.first_init_state = j.at("first_init_state").get<int64_t>();
    for (const auto& tj : j.at("tasks")) {
      TaskEvalResult t;
      t.task_id = tj.at("task_id").get<int64_t>();
      t.task_name = tj.at("task_name").get<std::string>();
      t.trials = tj.at("trials").get<int64_t>();
      t.successes = tj.at("successes").get<int64_t>();
      t.success_rate = tj.at("success_rate").get<double>();
      t.avg_t_steps = number_or_nan(tj, "avg_t_steps");
      t.init_states = tj.at("init_states").get<std::vector<int64_t>>();
      for (int v : tj.at("success").get<std::vector<int>>()) t.success.push_back(v != 0 ? 1 : 0);
      t.lengths = tj.at("lengths").get<std::vector<int64_t>>();
      if (static_cast<int64_t>(t.success.size()) != t.trials || static_cast<int64_t>(t.lengths.size()) != t.trials ||
          static_cast<int64_t>(t.init_states.size()) != t.trials) {
        throw Error("task " + std::to_string(t.task_id) + ": per-trial lists do not have `trials` entries",
                    {file, "", "tasks"});
      }
      r.tasks.push_back(std::move(t));
    }
    r.method = j.value("method", std::string());
    r.training_seed = j.value("training_seed", int64_t{-1});
    r.round = j.value("round", int64_t{-1});
    r.objective = j.value("objective", std::string());
    r.guidance = j.value("guidance", std::string());
    return r;
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("evaluation result JSON: ") + e.what(), {file, "", ""});
  }
}

EvalResult EvalResult::load(const std::string& path) { return from_json(read_text_file(path), path); }

std::string EvalResult::to_text() const {
  std::ostringstream out;
  char line[256];
  auto steps_text = [](double v) {
    char buf[32] = "-";
    if (!std::isnan(v)) std::snprintf(buf, sizeof buf, "%.1f", v);
    return std::string(buf);
  };
  for (const TaskEvalResult& t : tasks) {
    std::snprintf(line, sizeof line, "task %2lld %-24s SR %5.1f%% (%lld/%lld)  AvgT %s\n",
                  static_cast<long long>(t.task_id), t.task_name.c_str(), 100.0 * t.success_rate,
                  static_cast<long long>(t.successes), static_cast<long long>(t.trials),
                  steps_text(t.avg_t_steps).c_str());
    out << line;
  }
  std::snprintf(line, sizeof line, "overall: SR %.1f%% (mean over %zu tasks, %lld/%lld trials)  AvgT %s steps\n",
                100.0 * success_rate, tasks.size(), static_cast<long long>(successes), static_cast<long long>(trials),
                steps_text(avg_t_steps).c_str());
  out << line;
  return out.str();
}

}  // namespace pace::eval

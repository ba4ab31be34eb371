// Credit from phase and progress: see phase_progress_credit.h.
#include "credit/phase_progress_credit.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "data/episode_store.h"

namespace pace {

std::map<int64_t, double> typical_success_lengths(const std::vector<EpisodeInfo>& episodes) {
  std::map<int64_t, std::pair<double, int64_t>> successes;
  std::map<int64_t, double> fallback;
  for (const EpisodeInfo& info : episodes) {
    double& f = fallback[info.task_id];
    f = info.step_limit > 0 ? static_cast<double>(info.step_limit) : std::max(f, static_cast<double>(info.num_samples));
    if (!info.success) continue;
    auto& [sum, n] = successes[info.task_id];
    sum += static_cast<double>(info.num_samples);
    ++n;
  }
  std::map<int64_t, double> out;
  for (const auto& [task, f] : fallback) {
    const auto it = successes.find(task);
    out[task] = it == successes.end() ? f : it->second.first / static_cast<double>(it->second.second);
  }
  return out;
}

std::vector<double> potential_cost(const std::vector<int16_t>& phase, const std::vector<float>& progress,
                                   int64_t num_phases, double typical_length, const std::string& episode,
                                   const std::string& progress_key) {
  if (progress.size() != phase.size() || phase.empty()) {
    throw Error("no " + progress_key + " of the episode's length to take credit from", {"", episode, progress_key});
  }
  if (num_phases < 1) throw Error("the number of phases is unknown", {"", episode, "num_phases"});
  const double phases = static_cast<double>(num_phases);
  std::vector<double> cost(phase.size());
  for (size_t t = 0; t < phase.size(); ++t) {
    if (phase[t] < 0 || phase[t] >= num_phases) {
      throw Error("phase " + std::to_string(phase[t]) + " outside [0, " + std::to_string(num_phases) + ") at frame " +
                      std::to_string(t),
                  {"", episode, "phase"});
    }
    if (!std::isfinite(progress[t])) {
      throw Error("progress is not finite at frame " + std::to_string(t), {"", episode, progress_key});
    }
    const double potential = (phase[t] + static_cast<double>(progress[t])) / phases;
    cost[t] = typical_length * (1.0 - potential);
  }
  return cost;
}

std::vector<double> privileged_progress_cost(const Episode& e, double typical_length) {
  return potential_cost(e.phase, e.progress_external, e.info.num_phases, typical_length, e.info.name,
                        "progress_external");
}

void use_privileged_progress_credit(CreditLabelling& labelling, const std::string& data_path,
                                    const CreditConfig& config, const RemainingCostModel& costs) {
  EpisodeReader reader(data_path);
  const std::map<int64_t, double> typical = typical_success_lengths(reader.episodes());
  ReadOptions only_targets;
  only_targets.images = false;
  only_targets.only_obs_keys = {"proprio"};  // the phase and progress columns come with every read
  std::vector<EpisodeCredit> credits;
  for (const EpisodeInfo& info : reader.episodes()) {
    const Episode e = reader.read(info.name, only_targets);
    const std::vector<double> cost = privileged_progress_cost(e, typical.at(info.task_id));
    auto it = labelling.labels.episodes.find(info.name);
    if (it == labelling.labels.episodes.end()) throw Error("the labelling has no such episode", {data_path, info.name, ""});
    it->second.floats["cost_privileged"] = std::vector<float>(cost.begin(), cost.end());
    credits.push_back({info.name, info, episode_credit(cost, info.success, costs.c_fail(info.task_id), costs.gamma(), config)});
  }
  replace_credit(labelling, std::move(credits), config, "privileged_progress", data_path);
}

}  // namespace pace

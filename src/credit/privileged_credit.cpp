// Credit from privileged progress: see privileged_credit.h.
#include "credit/privileged_credit.h"

#include <cmath>
#include <map>

#include "core/error.h"
#include "data/episode_store.h"

namespace pace {

std::vector<double> privileged_progress_cost(const Episode& e, double typical_length) {
  const size_t T = e.phase.size();
  if (e.progress_external.size() != T || T == 0) {
    throw Error("no privileged progress (progress_external) to take credit from", {"", e.info.name, "progress_external"});
  }
  if (e.info.num_phases < 1) throw Error("the number of phases is unknown", {"", e.info.name, "num_phases"});
  const double phases = static_cast<double>(e.info.num_phases);
  std::vector<double> cost(T);
  for (size_t t = 0; t < T; ++t) {
    const int phase = e.phase[t];
    const float q = e.progress_external[t];
    if (phase < 0 || phase >= e.info.num_phases) {
      throw Error("phase " + std::to_string(phase) + " outside [0, num_phases) at frame " + std::to_string(t),
                  {"", e.info.name, "phase"});
    }
    if (!std::isfinite(q)) throw Error("progress is not finite at frame " + std::to_string(t), {"", e.info.name, "progress_external"});
    const double potential = (phase + static_cast<double>(q)) / phases;
    cost[t] = typical_length * (1.0 - potential);
  }
  return cost;
}

void use_privileged_progress_credit(CreditLabelling& labelling, const std::string& data_path,
                                    const CreditConfig& config, const RemainingCostModel& costs) {
  EpisodeReader reader(data_path);
  // L_task: the mean length of the task's successful episodes; the step limit without one.
  std::map<int64_t, std::pair<double, int64_t>> success_lengths;
  std::map<int64_t, double> step_limit;
  for (const EpisodeInfo& info : reader.episodes()) {
    step_limit[info.task_id] = static_cast<double>(info.step_limit);
    if (!info.success) continue;
    auto& [sum, n] = success_lengths[info.task_id];
    sum += static_cast<double>(info.num_samples);
    ++n;
  }
  auto typical_length = [&](int64_t task) {
    const auto it = success_lengths.find(task);
    return it == success_lengths.end() ? step_limit.at(task) : it->second.first / static_cast<double>(it->second.second);
  };
  ReadOptions only_targets;
  only_targets.images = false;
  only_targets.only_obs_keys = {"proprio"};  // the phase and progress columns come with every read
  std::vector<EpisodeCredit> credits;
  for (const EpisodeInfo& info : reader.episodes()) {
    const Episode e = reader.read(info.name, only_targets);
    const std::vector<double> cost = privileged_progress_cost(e, typical_length(info.task_id));
    std::vector<double> credit =
        credit_scores(cost, info.success, costs.c_fail(info.task_id), costs.gamma(), config.horizon);
    auto it = labelling.labels.episodes.find(info.name);
    if (it == labelling.labels.episodes.end()) throw Error("the labelling has no such episode", {data_path, info.name, ""});
    it->second.floats["cost_privileged"] = std::vector<float>(cost.begin(), cost.end());
    it->second.floats["credit"] = std::vector<float>(credit.begin(), credit.end());
    credits.push_back({info.name, info, std::move(credit)});
  }
  labelling.conditions = assign_conditions(credits, config);
  for (auto& [name, l] : labelling.labels.episodes) l.ints["condition"] = labelling.conditions.condition.at(name);
  labelling.labels.string_attrs["thresholds"] = labelling.conditions.thresholds_json();
  labelling.labels.string_attrs["credit_source"] = "privileged_progress";
}

}  // namespace pace

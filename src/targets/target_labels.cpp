#include "targets/target_labels.h"

#include <algorithm>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "data/episode_store.h"

namespace pace {

RemainingCostModel RemainingCostModel::fit(const std::vector<EpisodeInfo>& episodes, const CostConfig& config) {
  if (!(config.gamma > 0.0 && config.gamma <= 1.0)) {
    throw Error("gamma must be in (0, 1], got " + std::to_string(config.gamma), {"", "", "gamma"});
  }
  RemainingCostModel model;
  model.gamma_ = config.gamma;
  std::map<int64_t, int64_t> horizon;  // step limit, else the longest episode
  for (const auto& info : episodes) {
    double c_fail = resolve_c_fail(config, info);
    auto it = model.c_fail_.find(info.task_id);
    if (it == model.c_fail_.end()) {
      model.c_fail_[info.task_id] = c_fail;
    } else if (it->second != c_fail) {
      throw Error("episodes of task_id " + std::to_string(info.task_id) + " disagree on the step limit",
                  {"", info.name, "step_limit"});
    }
    int64_t h = std::max(info.step_limit, info.num_samples);
    horizon[info.task_id] = std::max(horizon[info.task_id], h);
  }
  std::map<int64_t, double> max_cost;
  for (const auto& [task, h] : horizon) max_cost[task] = max_remaining_cost(h, config.gamma, model.c_fail_[task]);
  model.normalizer_ = CostNormalizer(max_cost);
  return model;
}

double RemainingCostModel::c_fail(int64_t task_id) const {
  auto it = c_fail_.find(task_id);
  if (it == c_fail_.end()) throw Error("no C_fail for task_id " + std::to_string(task_id));
  return it->second;
}

std::vector<double> RemainingCostModel::targets(const EpisodeInfo& info) const {
  return remaining_cost_targets(info.num_samples, info.success, gamma_, c_fail(info.task_id));
}

std::vector<double> RemainingCostModel::targets_norm(const EpisodeInfo& info) const {
  std::vector<double> y = targets(info);
  for (double& v : y) v = normalizer_.normalize(info.task_id, v);
  return y;
}

std::string RemainingCostModel::to_json() const {
  nlohmann::json j;
  j["gamma"] = gamma_;
  j["c_fail"] = nlohmann::json::object();
  for (const auto& [task, value] : c_fail_) j["c_fail"][std::to_string(task)] = value;
  j["max_cost"] = nlohmann::json::parse(normalizer_.to_json());
  return j.dump();
}

RemainingCostModel RemainingCostModel::from_json(const std::string& json) {
  RemainingCostModel model;
  try {
    auto j = nlohmann::json::parse(json);
    model.gamma_ = j.at("gamma").get<double>();
    for (auto it = j.at("c_fail").begin(); it != j.at("c_fail").end(); ++it) {
      model.c_fail_[std::stoll(it.key())] = it.value().get<double>();
    }
    model.normalizer_ = CostNormalizer::from_json(j.at("max_cost").dump());
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(std::string("invalid remaining-cost model JSON: ") + e.what());
  }
  return model;
}

LabelsFile target_labels_for_store(const std::string& data_path, const CostConfig& config) {
  EpisodeReader reader(data_path);
  RemainingCostModel model;
  try {
    model = RemainingCostModel::fit(reader.episodes(), config);
  } catch (const Error& e) {
    ErrorContext where = e.context();
    where.file = data_path;
    throw Error(e.message(), where);
  }
  LabelsFile labels;
  labels.number_attrs["gamma"] = model.gamma();
  labels.string_attrs["cost_model"] = model.to_json();
  labels.string_attrs["source_data"] = data_path;
  for (const auto& info : reader.episodes()) {
    EpisodeLabels episode;
    auto y = model.targets(info);
    auto y_norm = model.targets_norm(info);
    episode.floats["cost_target"] = std::vector<float>(y.begin(), y.end());
    episode.floats["cost_target_norm"] = std::vector<float>(y_norm.begin(), y_norm.end());
    labels.episodes[info.name] = std::move(episode);
  }
  return labels;
}

}  // namespace pace

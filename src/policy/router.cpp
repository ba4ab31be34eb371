#include "policy/router.h"

#include <cmath>
#include <cstdio>

#include <nlohmann/json.hpp>

#include "core/error.h"

namespace pace {

namespace {
std::string two_decimals(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.2f", v);
  return buf;
}
}  // namespace

RouterDecision route_objective(double average_success_rate, const RouterConfig& config, int64_t round) {
  if (!(config.boundary >= 0.0 && config.boundary <= 1.0)) {
    throw Error("router boundary must be in [0, 1], got " + std::to_string(config.boundary), {"", "", "router.boundary"});
  }
  if (!std::isfinite(average_success_rate) || average_success_rate < 0.0 || average_success_rate > 1.0) {
    throw Error("success rate must be in [0, 1], got " + std::to_string(average_success_rate), {"", "", "success_rate"});
  }
  RouterDecision d;
  d.round = round;
  d.success_rate = average_success_rate;
  d.boundary = config.boundary;
  // At or below the boundary the critic's coverage is limited: use only reliable positives.
  const bool at_or_below = average_success_rate <= config.boundary;
  d.choice = at_or_below ? PolicyObjective::kPrcfg : PolicyObjective::kFacd;
  d.reason = "success " + two_decimals(average_success_rate) + (at_or_below ? " <= " : " > ") + "boundary " +
             two_decimals(config.boundary) + ": " + objective_name(d.choice);
  return d;
}

RouterDecision route_objective(const std::map<int64_t, double>& task_success_rates, const RouterConfig& config,
                               int64_t round) {
  if (task_success_rates.empty()) throw Error("router needs the success rate of at least one task", {"", "", "success_rate"});
  double sum = 0.0;
  for (const auto& [task, rate] : task_success_rates) {
    if (!std::isfinite(rate) || rate < 0.0 || rate > 1.0) {
      throw Error("success rate of task " + std::to_string(task) + " must be in [0, 1], got " + std::to_string(rate),
                  {"", "", "success_rate"});
    }
    sum += rate;
  }
  RouterDecision d = route_objective(sum / static_cast<double>(task_success_rates.size()), config, round);
  d.task_success = task_success_rates;
  return d;
}

std::string RouterDecision::to_json() const {
  nlohmann::json j;
  j["round"] = round;
  j["choice"] = objective_name(choice);
  j["success_rate"] = success_rate;
  j["boundary"] = boundary;
  nlohmann::json tasks = nlohmann::json::object();
  for (const auto& [task, rate] : task_success) tasks[std::to_string(task)] = rate;
  j["task_success"] = tasks;
  j["reason"] = reason;
  return j.dump();
}

RouterDecision RouterDecision::from_json(const std::string& json) {
  RouterDecision d;
  try {
    auto j = nlohmann::json::parse(json);
    d.round = j.at("round").get<int64_t>();
    d.choice = parse_objective(j.at("choice").get<std::string>());
    d.success_rate = j.at("success_rate").get<double>();
    d.boundary = j.at("boundary").get<double>();
    for (const auto& [task, rate] : j.at("task_success").items()) d.task_success[std::stoll(task)] = rate.get<double>();
    d.reason = j.at("reason").get<std::string>();
  } catch (const std::exception& e) {
    throw Error(std::string("router decision JSON is malformed: ") + e.what(), {"", "", "router"});
  }
  return d;
}

}  // namespace pace

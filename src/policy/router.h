#pragma once
// PPD's router (paper, "PPD: Progressive Policy Distillation"): each round, given the incoming
// policy's average rollout success rate over tasks, choose PR-CFG at or below the boundary
// (nominally 50%) and FACD above it. The decision is recomputed every round, so a later round
// can go back to PR-CFG. Torch-free.
#include <cstdint>
#include <map>
#include <string>

#include "core/config_fields.h"
#include "policy/policy_config.h"

namespace pace {

struct RouterConfig {
  double boundary = 0.5;  // the paper's nominal transition boundary, in [0, 1]

  template <class V>
  void fields(V& v) {
    v("boundary", boundary, config_fields::InRange{0.0, 1.0});
  }
};

struct RouterDecision {
  int64_t round = 0;
  PolicyObjective choice = PolicyObjective::kPrcfg;
  double success_rate = 0.0;             // the average over tasks that decided
  std::map<int64_t, double> task_success;  // per-task rates it was averaged from (may be empty)
  double boundary = 0.5;
  std::string reason;  // e.g. "success 0.42 <= boundary 0.50: prcfg"
  std::string to_json() const;
  static RouterDecision from_json(const std::string& json);
};

// Chooses from an average success rate in [0, 1]; anything else is a pace::Error.
RouterDecision route_objective(double average_success_rate, const RouterConfig& config, int64_t round = 0);
// Averages per-task success rates (each task counts once, as the paper averages over tasks).
RouterDecision route_objective(const std::map<int64_t, double>& task_success_rates, const RouterConfig& config,
                               int64_t round = 0);

}  // namespace pace

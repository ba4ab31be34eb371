#include "targets/remaining_cost.h"

#include <cmath>

#include "core/error.h"

namespace pace {

double terminal_cost(bool success, double c_fail) { return success ? 0.0 : c_fail; }

std::vector<double> remaining_cost_targets(int64_t num_samples, bool success, double gamma, double c_fail) {
  if (num_samples <= 0) throw Error("remaining-cost targets need at least one frame");
  if (!(gamma > 0.0 && gamma <= 1.0)) throw Error("gamma must be in (0, 1], got " + std::to_string(gamma));
  if (!success && !(c_fail >= 0.0)) throw Error("C_fail must be non-negative, got " + std::to_string(c_fail));
  std::vector<double> y(static_cast<size_t>(num_samples));
  // eq (2) by backward recursion: y_T = c_term, y_t = c_t + gamma * y_{t+1} with c_t = 1.
  double next = terminal_cost(success, c_fail);
  for (int64_t t = num_samples - 1; t >= 0; --t) {
    next = 1.0 + gamma * next;
    y[static_cast<size_t>(t)] = next;
  }
  return y;
}

double resolve_c_fail(const CostConfig& config, const EpisodeInfo& info) {
  if (config.c_fail >= 0.0) return config.c_fail;
  if (info.step_limit > 0) return static_cast<double>(info.step_limit);
  throw Error("unknown task '" + info.task_name + "' (task_id " + std::to_string(info.task_id) +
                  "): no step limit to default C_fail to; pass --c-fail",
              {"", info.name, "step_limit"});
}

double max_remaining_cost(int64_t max_length, double gamma, double c_fail) {
  if (max_length <= 0) throw Error("max_length must be positive");
  // A failure of max_length frames: sum_{s<L} gamma^s + gamma^L C_fail.
  double survival = gamma == 1.0 ? static_cast<double>(max_length)
                                 : (1.0 - std::pow(gamma, static_cast<double>(max_length))) / (1.0 - gamma);
  return survival + std::pow(gamma, static_cast<double>(max_length)) * c_fail;
}

}  // namespace pace

#pragma once
// Maps remaining cost in return units to [0,1] per task and back, and discretises [0,1]
// into B shared bins for the distributional critic (eq 6).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace pace {

// Per-task scale: cost_norm = cost / max_cost[task], clipped to [0,1]. The maxima are
// recorded with the labels and in critic checkpoints so predictions can be inverse-mapped.
class CostNormalizer {
 public:
  CostNormalizer() = default;
  explicit CostNormalizer(std::map<int64_t, double> max_cost_by_task);
  double normalize(int64_t task_id, double cost) const;
  double denormalize(int64_t task_id, double cost_norm) const;
  double max_cost(int64_t task_id) const;  // pace::Error for an unknown task
  bool has_task(int64_t task_id) const { return max_cost_.count(task_id) != 0; }
  const std::map<int64_t, double>& max_cost_by_task() const { return max_cost_; }
  // {"3": 820.0, ...}
  std::string to_json() const;
  static CostNormalizer from_json(const std::string& json);

 private:
  std::map<int64_t, double> max_cost_;
};

// B equally spaced bin centres on [0,1]: b_j = j / (B-1).
class CostBins {
 public:
  explicit CostBins(int64_t num_bins = 201);
  int64_t size() const { return static_cast<int64_t>(centres_.size()); }
  const std::vector<double>& centres() const { return centres_; }
  // Two-hot categorical target: mass split between the two neighbouring centres so that
  // sum_j p_j b_j equals the (clipped) value exactly. Writes size() probabilities.
  void two_hot(double value_norm, float* probabilities) const;
  std::vector<float> two_hot(double value_norm) const;
  // sum_j b_j p_j
  double expectation(const float* probabilities) const;

 private:
  std::vector<double> centres_;
};

}  // namespace pace

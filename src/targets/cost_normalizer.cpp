#include "targets/cost_normalizer.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "core/error.h"

namespace pace {

CostNormalizer::CostNormalizer(std::map<int64_t, double> max_cost_by_task) : max_cost_(std::move(max_cost_by_task)) {
  for (const auto& [task, value] : max_cost_) {
    if (!(value > 0.0) || !std::isfinite(value)) {
      throw Error("normaliser maximum for task " + std::to_string(task) + " must be positive");
    }
  }
}

double CostNormalizer::max_cost(int64_t task_id) const {
  auto it = max_cost_.find(task_id);
  if (it == max_cost_.end()) throw Error("no cost normalisation for task_id " + std::to_string(task_id));
  return it->second;
}

double CostNormalizer::normalize(int64_t task_id, double cost) const {
  return std::clamp(cost / max_cost(task_id), 0.0, 1.0);
}

double CostNormalizer::denormalize(int64_t task_id, double cost_norm) const { return cost_norm * max_cost(task_id); }

std::string CostNormalizer::to_json() const {
  nlohmann::json j = nlohmann::json::object();
  for (const auto& [task, value] : max_cost_) j[std::to_string(task)] = value;
  return j.dump();
}

CostNormalizer CostNormalizer::from_json(const std::string& json) {
  std::map<int64_t, double> values;
  try {
    auto j = nlohmann::json::parse(json);
    for (auto it = j.begin(); it != j.end(); ++it) values[std::stoll(it.key())] = it.value().get<double>();
  } catch (const std::exception& e) {
    throw Error(std::string("invalid cost normalisation JSON: ") + e.what());
  }
  return CostNormalizer(std::move(values));
}

CostBins::CostBins(int64_t num_bins) {
  if (num_bins < 2) throw Error("need at least 2 cost bins, got " + std::to_string(num_bins));
  centres_.resize(static_cast<size_t>(num_bins));
  for (int64_t j = 0; j < num_bins; ++j) centres_[static_cast<size_t>(j)] = static_cast<double>(j) / (num_bins - 1);
}

void CostBins::two_hot(double value_norm, float* probabilities) const {
  const int64_t B = size();
  std::fill(probabilities, probabilities + B, 0.0f);
  double x = std::clamp(value_norm, 0.0, 1.0) * static_cast<double>(B - 1);
  int64_t lower = std::min<int64_t>(static_cast<int64_t>(std::floor(x)), B - 2);
  double upper_weight = x - static_cast<double>(lower);
  probabilities[lower] = static_cast<float>(1.0 - upper_weight);
  probabilities[lower + 1] = static_cast<float>(upper_weight);
}

std::vector<float> CostBins::two_hot(double value_norm) const {
  std::vector<float> p(static_cast<size_t>(size()));
  two_hot(value_norm, p.data());
  return p;
}

double CostBins::expectation(const float* probabilities) const {
  double sum = 0.0;
  for (size_t j = 0; j < centres_.size(); ++j) sum += centres_[j] * probabilities[j];
  return sum;
}

}  // namespace pace

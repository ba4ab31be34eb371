#pragma once
// The remaining-cost model of a dataset: per-task C_fail and normalisation fitted from the
// episodes' attributes, then eq (2) targets in return units and in [0,1] for any episode.
// The critic trains on it; `pace data targets` writes it to a labels file.
#include <map>
#include <string>
#include <vector>

#include "data/episode.h"
#include "data/labels_store.h"
#include "targets/cost_normalizer.h"
#include "targets/remaining_cost.h"

namespace pace {

class RemainingCostModel {
 public:
  RemainingCostModel() = default;
  // Per task: C_fail from config or the step limit (resolve_c_fail); maximum cost for
  // normalisation = a failure at the step limit (or at the longest episode seen when the
  // step limit is unknown).
  static RemainingCostModel fit(const std::vector<EpisodeInfo>& episodes, const CostConfig& config);

  double gamma() const { return gamma_; }
  double c_fail(int64_t task_id) const;
  const CostNormalizer& normalizer() const { return normalizer_; }
  std::vector<double> targets(const EpisodeInfo& info) const;       // return units, eq (2)
  std::vector<double> targets_norm(const EpisodeInfo& info) const;  // in [0,1]

  std::string to_json() const;  // {"gamma":..,"c_fail":{"0":..},"max_cost":{"0":..}}
  static RemainingCostModel from_json(const std::string& json);

 private:
  double gamma_ = 1.0;
  std::map<int64_t, double> c_fail_;
  CostNormalizer normalizer_;
};

// Labels file with `cost_target` and `cost_target_norm` for every demo of `data_path`;
// attributes gamma, cost_model (JSON), source_data.
LabelsFile target_labels_for_store(const std::string& data_path, const CostConfig& config);

}  // namespace pace

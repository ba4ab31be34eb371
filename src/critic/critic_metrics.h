#pragma once
// Critic metrics of the paper's evaluation, in return units (predictions inverse-mapped
// through the normaliser before they get here): Held-out MAE over all frames given,
// Boundary MAE over frames within +-radius steps of a phase transition, and the boundary
// ranking correlation (Spearman between predicted and target cost over boundary frames);
// overall, per task and per outcome, for the corrected cost C_hat and the raw expectation
// C_raw. The split by outcome separates the error a value cannot avoid (an expectation over
// success and failure, scored against the one realised return) from the error within an
// outcome, which is where a phase-progress correction can act (docs/experiments.md,
// 2026-12-14 session 4).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace pace {

struct CriticEpisodeResult {
  int64_t task_id = -1;
  int outcome = -1;              // 1 success, 0 failure, -1 unknown (not in the per-outcome split)
  std::vector<double> target;    // eq (2) target, return units
  std::vector<double> cost_hat;  // corrected prediction, return units
  std::vector<double> cost_raw;  // base-critic expectation, return units
  std::vector<int16_t> phase;    // privileged phase labels, -1 unknown
  // Optional (empty: not scored): the heads' predictions and the progress labels.
  std::vector<int16_t> phase_pred;     // argmax z, -1 without a phase head
  std::vector<float> progress_pred;    // p, NaN without a progress head
  std::vector<float> progress_target;  // eq (8) progress labels, NaN unknown
};

struct CostErrorFigures {
  double heldout_mae = 0.0;
  double boundary_mae = 0.0;       // NaN when no frame is near a transition
  double boundary_spearman = 0.0;  // NaN with fewer than 2 boundary frames or constant values
};

struct CriticMetricGroup {
  int64_t episodes = 0;
  int64_t frames = 0;
  int64_t boundary_frames = 0;
  CostErrorFigures hat;  // C_hat
  CostErrorFigures raw;  // C_raw
  // Heads of eq (5) on frames with a label (NaN when none is scored).
  int64_t phase_frames = 0;
  double phase_accuracy = 0.0;  // argmax z == phase label
  int64_t progress_frames = 0;
  double progress_mae = 0.0;  // |p - progress label|
};

struct CriticMetrics {
  int64_t boundary_radius = 10;
  CriticMetricGroup overall;
  std::map<int64_t, CriticMetricGroup> per_task;
  std::map<std::string, CriticMetricGroup> per_outcome;  // "success", "failure": those present
  std::string to_json() const;  // NaN written as null
  std::string to_text() const;
};

CriticMetrics compute_critic_metrics(const std::vector<CriticEpisodeResult>& episodes, int64_t boundary_radius = 10);

// Spearman's rho with average ranks for ties (Pearson correlation of the ranks).
double spearman_correlation(const std::vector<double>& a, const std::vector<double>& b);

}  // namespace pace

// Critic metrics against hand-computed values.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "critic/critic_metrics.h"

namespace pace {
namespace {

TEST(Spearman, KnownValues) {
  EXPECT_DOUBLE_EQ(spearman_correlation({1, 2, 3, 4}, {10, 20, 30, 40}), 1.0);
  EXPECT_DOUBLE_EQ(spearman_correlation({1, 2, 3, 4}, {4, 3, 2, 1}), -1.0);
  // Monotone but non-linear: still 1.
  EXPECT_DOUBLE_EQ(spearman_correlation({1, 2, 3, 4, 5}, {1, 8, 27, 64, 125}), 1.0);
  // Ties get average ranks: a = {1, 2, 2, 3} -> ranks {1, 2.5, 2.5, 4}; b = {1, 2, 3, 4}.
  // Pearson of ranks: cov = (-1.5)(-1.5) + 0(-0.5) + 0(0.5) + 1.5(1.5) = 4.5; var_a = 4.5, var_b = 5.
  EXPECT_NEAR(spearman_correlation({1, 2, 2, 3}, {1, 2, 3, 4}), 4.5 / std::sqrt(4.5 * 5.0), 1e-12);
  // d^2 formula without ties: {1,2,3,4,5} vs {2,1,4,3,5}: sum d^2 = 4, rho = 1 - 6*4/(5*24) = 0.8.
  EXPECT_NEAR(spearman_correlation({1, 2, 3, 4, 5}, {2, 1, 4, 3, 5}), 0.8, 1e-12);
  EXPECT_TRUE(std::isnan(spearman_correlation({1}, {2})));
  EXPECT_TRUE(std::isnan(spearman_correlation({1, 1, 1}, {1, 2, 3})));
  EXPECT_THROW(spearman_correlation({1, 2}, {1}), Error);
}

TEST(CriticMetrics, HandComputedEpisode) {
  // 30 frames, one transition at t = 15, radius 10: boundary frames t = 5..25 (21 frames).
  CriticEpisodeResult e;
  e.task_id = 3;
  for (int t = 0; t < 30; ++t) {
    e.target.push_back(30.0 - t);
    e.cost_hat.push_back(30.0 - t + (t % 2 == 0 ? 1.0 : -1.0));  // error 1 everywhere
    e.cost_raw.push_back(15.0);                                    // constant
    e.phase.push_back(t < 15 ? 0 : 1);
  }
  CriticMetrics m = compute_critic_metrics({e}, 10);
  EXPECT_EQ(m.overall.frames, 30);
  EXPECT_EQ(m.overall.boundary_frames, 21);
  EXPECT_DOUBLE_EQ(m.overall.hat.heldout_mae, 1.0);
  EXPECT_DOUBLE_EQ(m.overall.hat.boundary_mae, 1.0);
  // Raw: |15 - (30 - t)| = |t - 15|; over t = 0..29 the sum is 120 + 105 = 225.
  EXPECT_DOUBLE_EQ(m.overall.raw.heldout_mae, 225.0 / 30.0);
  // Boundary t = 5..25: sum |t - 15| = 2 * 55 = 110.
  EXPECT_DOUBLE_EQ(m.overall.raw.boundary_mae, 110.0 / 21.0);
  EXPECT_TRUE(std::isnan(m.overall.raw.boundary_spearman));  // constant prediction
  // The alternating error only swaps neighbours' order: still strongly rank-correlated.
  EXPECT_GT(m.overall.hat.boundary_spearman, 0.95);
  ASSERT_EQ(m.per_task.count(3), 1u);
  EXPECT_DOUBLE_EQ(m.per_task.at(3).hat.heldout_mae, 1.0);

  // A second task with no transitions: no boundary frames, MAE pooled by frames overall.
  CriticEpisodeResult f;
  f.task_id = 5;
  f.target = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
  f.cost_hat = {4, 5, 6, 7, 8, 9, 10, 11, 12, 13};  // error 3
  f.cost_raw = f.target;
  f.phase.assign(10, 0);
  CriticMetrics two = compute_critic_metrics({e, f}, 10);
  EXPECT_DOUBLE_EQ(two.overall.hat.heldout_mae, (30.0 * 1.0 + 10.0 * 3.0) / 40.0);
  EXPECT_EQ(two.per_task.at(5).boundary_frames, 0);
  EXPECT_TRUE(std::isnan(two.per_task.at(5).hat.boundary_mae));
  auto j = nlohmann::json::parse(two.to_json());
  EXPECT_TRUE(j["per_task"]["5"]["cost_hat"]["boundary_mae"].is_null());
  EXPECT_DOUBLE_EQ(j["overall"]["cost_hat"]["heldout_mae"].get<double>(), 1.5);
  EXPECT_NE(two.to_text().find("task 5"), std::string::npos);
}

TEST(CriticMetrics, PerOutcomeGroupsPoolOnlyTheirEpisodes) {
  // A success with error 1 on every frame, a failure with error 5, an episode of unknown
  // outcome with error 9: the outcome groups hold one episode each, the overall group all three.
  auto episode = [](int outcome, double error) {
    CriticEpisodeResult e;
    e.task_id = 0;
    e.outcome = outcome;
    for (int t = 0; t < 20; ++t) {
      e.target.push_back(20.0 - t);
      e.cost_hat.push_back(20.0 - t + error);
      e.cost_raw.push_back(20.0 - t - 2.0 * error);
      e.phase.push_back(t < 10 ? 0 : 1);
    }
    return e;
  };
  CriticMetrics m = compute_critic_metrics({episode(1, 1.0), episode(0, 5.0), episode(-1, 9.0)}, 10);
  ASSERT_EQ(m.per_outcome.size(), 2u);
  EXPECT_EQ(m.per_outcome.at("success").episodes, 1);
  EXPECT_DOUBLE_EQ(m.per_outcome.at("success").hat.heldout_mae, 1.0);
  EXPECT_DOUBLE_EQ(m.per_outcome.at("success").raw.boundary_mae, 2.0);
  EXPECT_EQ(m.per_outcome.at("failure").episodes, 1);
  EXPECT_DOUBLE_EQ(m.per_outcome.at("failure").hat.heldout_mae, 5.0);
  EXPECT_DOUBLE_EQ(m.per_outcome.at("failure").raw.heldout_mae, 10.0);
  EXPECT_EQ(m.overall.episodes, 3);
  EXPECT_DOUBLE_EQ(m.overall.hat.heldout_mae, 5.0);  // (1 + 5 + 9) / 3, equal frame counts
  auto j = nlohmann::json::parse(m.to_json());
  EXPECT_DOUBLE_EQ(j["per_outcome"]["failure"]["cost_hat"]["heldout_mae"].get<double>(), 5.0);
  EXPECT_NE(m.to_text().find("successes"), std::string::npos);
  EXPECT_NE(m.to_text().find("failures"), std::string::npos);
  // Only failures: no success group.
  EXPECT_EQ(compute_critic_metrics({episode(0, 1.0)}, 10).per_outcome.count("success"), 0u);
}

TEST(CriticMetrics, PhaseAccuracyAndProgressMaeOnLabelledFrames) {
  CriticEpisodeResult e;
  e.task_id = 0;
  e.target = {4, 3, 2, 1};
  e.cost_hat = e.target;
  e.cost_raw = e.target;
  e.phase = {0, 0, 1, -1};           // the last frame has no label
  e.phase_pred = {0, 1, 1, 1};       // 2 of 3 labelled frames right
  const float nan = std::numeric_limits<float>::quiet_NaN();
  e.progress_target = {0.5f, 1.0f, nan, nan};
  e.progress_pred = {0.25f, 0.75f, 0.5f, 0.5f};
  CriticMetrics m = compute_critic_metrics({e}, 1);
  EXPECT_EQ(m.overall.phase_frames, 3);
  EXPECT_DOUBLE_EQ(m.overall.phase_accuracy, 2.0 / 3.0);
  EXPECT_EQ(m.overall.progress_frames, 2);
  EXPECT_DOUBLE_EQ(m.overall.progress_mae, 0.25);
  auto j = nlohmann::json::parse(m.to_json());
  EXPECT_NEAR(j["per_task"]["0"]["phase_accuracy"].get<double>(), 2.0 / 3.0, 1e-12);
  EXPECT_NE(m.to_text().find("phase acc"), std::string::npos);
  // Without head predictions (the raw variant) nothing is scored.
  e.phase_pred.clear();
  e.progress_pred.clear();
  CriticMetrics none = compute_critic_metrics({e}, 1);
  EXPECT_EQ(none.overall.phase_frames, 0);
  EXPECT_TRUE(std::isnan(none.overall.phase_accuracy));
  EXPECT_TRUE(nlohmann::json::parse(none.to_json())["overall"]["phase_accuracy"].is_null());
}

}  // namespace
}  // namespace pace

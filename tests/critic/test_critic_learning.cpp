// Learning tests on small synthetic episodes: the critic beats a constant predictor on held-out
// episodes, and on episodes whose single frames are ambiguous between phases the full
// GLC-Critic's Boundary MAE is clearly below the raw (single-frame, ReCAP) critic's: the
// paper's central claim in miniature. Sizes are cut (critic_test_data.h) to keep the suite
// within a few minutes on one thread.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "critic/critic.h"
#include "critic/critic_metrics.h"
#include "critic_test_data.h"

namespace pace {
namespace {

using critic_test::small_config;

std::vector<const Episode*> pointers(const std::vector<Episode>& episodes) {
  std::vector<const Episode*> p;
  for (const auto& e : episodes) p.push_back(&e);
  return p;
}

TEST(CriticLearning, HeldOutMaeWellBelowConstantPredictor) {
  Rng rng(21);
  Dataset train;
  for (int i = 0; i < 18; ++i) {
    for (int64_t task : {0, 1}) train.episodes.push_back(critic_test::progress_task(task, i % 3 != 0, rng));
  }
  std::vector<Episode> held_out;
  for (int i = 0; i < 6; ++i) {
    for (int64_t task : {0, 1}) held_out.push_back(critic_test::progress_task(task, i % 3 != 0, rng));
  }
  CriticConfig cfg = small_config(CriticVariant::kFull);
  cfg.stage1_epochs = 30;
  cfg.stage2_epochs = 15;
  Critic critic = Critic::train({{"progress.h5", train}}, cfg);
  CriticMetrics m = compute_critic_metrics(critic_episode_results(critic, pointers(held_out)), 10);

  // The best constant for MAE is the median of the held-out targets themselves.
  std::vector<double> targets;
  for (const auto& e : held_out) {
    auto y = critic.cost_model().targets(e.info);
    targets.insert(targets.end(), y.begin(), y.end());
  }
  std::vector<double> sorted = targets;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
  const double median = sorted[sorted.size() / 2];
  double constant_mae = 0.0;
  for (double y : targets) constant_mae += std::abs(y - median);
  constant_mae /= static_cast<double>(targets.size());
  std::printf("held-out MAE: critic %.2f (raw expectation %.2f), best constant %.2f\n", m.overall.hat.heldout_mae,
              m.overall.raw.heldout_mae, constant_mae);
  EXPECT_LT(m.overall.hat.heldout_mae, 0.5 * constant_mae);
  for (const auto& [task, g] : m.per_task) EXPECT_LT(g.hat.heldout_mae, 0.6 * constant_mae) << "task " << task;
}

TEST(CriticLearning, FullCriticResolvesPhaseAmbiguityAtBoundaries) {
  Rng rng(5);
  Dataset train;
  for (int i = 0; i < 36; ++i) train.episodes.push_back(critic_test::out_and_back(rng.integer(28, 32), rng));
  std::vector<Episode> held_out;
  for (int i = 0; i < 10; ++i) held_out.push_back(critic_test::out_and_back(rng.integer(28, 32), rng));

  CriticConfig full_cfg = small_config(CriticVariant::kFull);
  full_cfg.stage1_epochs = 25;
  full_cfg.stage2_epochs = 25;
  CriticConfig raw_cfg = full_cfg;
  raw_cfg.variant = CriticVariant::kRaw;
  Critic full = Critic::train({{"out_and_back.h5", train}}, full_cfg);
  Critic raw = Critic::train({{"out_and_back.h5", train}}, raw_cfg);
  CriticMetrics mf = compute_critic_metrics(critic_episode_results(full, pointers(held_out)), 10);
  CriticMetrics mr = compute_critic_metrics(critic_episode_results(raw, pointers(held_out)), 10);
  std::printf("boundary MAE: full %.2f, raw %.2f; held-out MAE: full %.2f, raw %.2f; boundary Spearman: full %.3f, raw %.3f\n",
              mf.overall.hat.boundary_mae, mr.overall.hat.boundary_mae, mf.overall.hat.heldout_mae,
              mr.overall.hat.heldout_mae, mf.overall.hat.boundary_spearman, mr.overall.hat.boundary_spearman);
  EXPECT_GT(mf.overall.boundary_frames, 0);
  EXPECT_LT(mf.overall.hat.boundary_mae, 0.6 * mr.overall.hat.boundary_mae);
  EXPECT_LT(mf.overall.hat.heldout_mae, 0.6 * mr.overall.hat.heldout_mae);
  EXPECT_GT(mf.overall.hat.boundary_spearman, mr.overall.hat.boundary_spearman);
  // The correction is what fixes it: the full critic's own single-frame expectation is as
  // ambiguous as the raw critic's.
  EXPECT_LT(mf.overall.hat.boundary_mae, 0.6 * mf.overall.raw.boundary_mae);
  // The phase head reads the direction of motion.
  CriticPrediction p = full.predict(held_out[0]);
  int64_t correct = 0;
  for (size_t t = 0; t < p.phase_pred.size(); ++t) correct += p.phase_pred[t] == held_out[0].phase[t] ? 1 : 0;
  EXPECT_GT(static_cast<double>(correct) / static_cast<double>(p.phase_pred.size()), 0.9);
}

TEST(CriticLearning, DeterministicForASeed) {
  Rng rng(3);
  Dataset train;
  for (int i = 0; i < 6; ++i) train.episodes.push_back(critic_test::out_and_back(rng.integer(20, 24), rng));
  CriticConfig cfg = small_config(CriticVariant::kFull);
  cfg.stage1_epochs = 2;
  cfg.stage2_epochs = 2;
  Critic a = Critic::train({{"d.h5", train}}, cfg);
  Critic b = Critic::train({{"d.h5", train}}, cfg);
  EXPECT_EQ(a.predict(train.episodes[0]).cost_hat, b.predict(train.episodes[0]).cost_hat);
  cfg.seed = 8;
  Critic c = Critic::train({{"d.h5", train}}, cfg);
  EXPECT_NE(a.predict(train.episodes[0]).cost_hat, c.predict(train.episodes[0]).cost_hat);
}

}  // namespace
}  // namespace pace

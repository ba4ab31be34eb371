// Credit (eq (10)), task-wise thresholds, protection, and the shift property.
// Hand-computed values are worked out in the comments; others come from
// tests/reference/credit_reference.py (numpy's default quantile; eq (10) as a literal window sum
// in exact fractions).
#include "credit/credit_labels.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "core/error.h"
#include "targets/remaining_cost.h"

namespace pace {
namespace {

constexpr int16_t kNone = static_cast<int16_t>(Condition::kNone);
constexpr int16_t kPos = static_cast<int16_t>(Condition::kPositive);
constexpr int16_t kNeg = static_cast<int16_t>(Condition::kNegative);

EpisodeCredit make_episode(const std::string& name, int64_t task, bool success, EpisodeSource source,
                           std::vector<double> credit) {
  EpisodeCredit e;
  e.name = name;
  e.info.name = name;
  e.info.task_id = task;
  e.info.success = success;
  e.info.source = source;
  e.info.num_samples = static_cast<int64_t>(credit.size());
  e.credit = std::move(credit);
  return e;
}

void expect_all_near(const std::vector<double>& got, const std::vector<double>& want, double tol) {
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i < got.size(); ++i) EXPECT_NEAR(got[i], want[i], tol) << "frame " << i;
}

// C_hat = [10, 7, 6, 2], T = 4, H = 2, gamma = 1, success (c_term = 0):
//   s_0 = 10 - (1 + 1 + C_hat_2) = 10 - 8 = 2
//   s_1 = 7 - (2 + C_hat_3) = 3
//   s_2 = 6 - (2 + c_term) = 4         (window reaches T: terminal cost stands in)
//   s_3 = 2 - (1 + c_term) = 1         (only one step left)
// Failure with c_fail = 20 changes the last two: 6 - 22 = -16, 2 - 21 = -19.
TEST(CreditScores, HandComputedGammaOne) {
  const std::vector<double> c = {10, 7, 6, 2};
  expect_all_near(credit_scores(c, true, 20, 1.0, 2), {2, 3, 4, 1}, 0);
  expect_all_near(credit_scores(c, false, 20, 1.0, 2), {2, 3, -16, -19}, 0);
}

// gamma = 0.5, H = 2: window survival 1 + 0.5 = 1.5, gamma^2 = 0.25; one step: 1, gamma = 0.5.
//   success: s_0 = 10 - (1.5 + 0.25 * 6) = 7, s_1 = 7 - (1.5 + 0.25 * 2) = 5,
//            s_2 = 6 - 1.5 = 4.5, s_3 = 2 - 1 = 1
//   failure c_fail = 20: s_2 = 6 - (1.5 + 0.25 * 20) = -0.5, s_3 = 2 - (1 + 0.5 * 20) = -9
TEST(CreditScores, HandComputedGammaBelowOne) {
  const std::vector<double> c = {10, 7, 6, 2};
  expect_all_near(credit_scores(c, true, 20, 0.5, 2), {7, 5, 4.5, 1}, 0);
  expect_all_near(credit_scores(c, false, 20, 0.5, 2), {7, 5, -0.5, -9}, 0);
}

// H = 10 > T = 4: every window reaches the end: s_t = C_hat_t - (T - t) for a success.
TEST(CreditScores, WindowLongerThanEpisode) {
  expect_all_near(credit_scores({10, 7, 6, 2}, true, 20, 1.0, 10), {6, 4, 4, 1}, 0);
  expect_all_near(credit_scores({10, 7, 6, 2}, false, 20, 1.0, 10), {-14, -16, -16, -19}, 0);
}

// A critic that predicts the target of eq (2) exactly has zero credit everywhere: eq (10)'s
// terminal handling is the same as eq (2)'s.
TEST(CreditScores, ExactTargetGivesZeroCredit) {
  for (bool success : {true, false}) {
    for (double gamma : {1.0, 0.97, 0.6}) {
      for (int horizon : {1, 3, 10, 40}) {
        const auto y = remaining_cost_targets(23, success, gamma, 50.0);
        for (double s : credit_scores(y, success, 50.0, gamma, horizon)) EXPECT_NEAR(s, 0.0, 1e-10);
      }
    }
  }
}

// Expected values: credit_reference.py, lines "credit ...".
TEST(CreditScores, MatchesReferenceScript) {
  const std::vector<double> c = {12.5, 11, 10.25, 9, 7.5, 7, 4, 3.5, 1.25};
  expect_all_near(credit_scores(c, true, 30, 0.9, 3),
                  {3.229, 2.8225, 2.437, 3.374, 2.2385, 3.37875, 1.29, 1.6, 0.25}, 1e-12);
  expect_all_near(credit_scores(c, false, 30, 0.9, 3),
                  {3.229, 2.8225, 2.437, 3.374, 2.2385, 3.37875, -20.58, -22.7, -26.75}, 1e-12);
  expect_all_near(credit_scores(c, false, 30, 1.0, 4), {1, 0, 2.25, 1.5, 2.25, -27, -29, -28.5, -29.75}, 1e-12);
  expect_all_near(credit_scores(c, true, 30, 0.75, 12),
                  {8.8003387451171875, 7.40045166015625, 6.783935546875, 5.7119140625, 4.44921875, 4.265625, 1.6875,
                   1.75, 0.25},
                  1e-12);
}

TEST(CreditScores, BadInput) {
  EXPECT_THROW(credit_scores({1, 2}, true, 10, 1.0, 0), Error);
  EXPECT_THROW(credit_scores({1, 2}, true, 10, 0.0, 3), Error);
  EXPECT_THROW(credit_scores({1, 2}, true, 10, 1.5, 3), Error);
  EXPECT_THROW(credit_scores({1, NAN}, true, 10, 1.0, 3), Error);
  EXPECT_THROW(credit_scores({1, 2}, false, -1, 1.0, 3), Error);
  EXPECT_TRUE(credit_scores({}, true, 10, 1.0, 3).empty());
}

// Expected values: credit_reference.py, lines "quantile q=..." (numpy.quantile, default method).
TEST(LinearQuantile, MatchesNumpy) {
  const std::vector<double> credits = {0.8, -1.25, 3.5, 0.0, 2.25, -0.5, 1.75, -2.0, 0.8, 4.0, -0.75, 1.0, 0.3};
  const std::vector<std::pair<double, double>> expected = {
      {0.0, -2},  {0.1, -1.1499999999999999}, {0.3, -0.20000000000000018}, {0.5, 0.80000000000000004},
      {0.7, 1.2999999999999989}, {0.75, 1.75}, {0.9, 3.2500000000000009}, {1.0, 4}};
  for (const auto& [q, want] : expected) EXPECT_NEAR(linear_quantile(credits, q), want, 1e-12) << "q=" << q;
  EXPECT_EQ(linear_quantile({5.0}, 0.3), 5.0);
  EXPECT_THROW(linear_quantile({}, 0.5), Error);
  EXPECT_THROW(linear_quantile({1, 2}, 1.5), Error);
}

// One successful rollout with credits 1..10, q_pos = q_neg = 0.3:
//   tau_pos = Q(0.7) = 1 + 0.7 * 9 = 7.3 -> 8, 9, 10 positive
//   tau_neg = Q(0.3) = 1 + 0.3 * 9 = 3.7 -> 1, 2, 3 negative
TEST(AssignConditions, QuantileThresholdsOnOneTask) {
  std::vector<double> credit;
  for (int i = 1; i <= 10; ++i) credit.push_back(i);
  const auto labels = assign_conditions({make_episode("demo_0", 0, true, EpisodeSource::kRollout, credit)}, {});
  const auto& th = labels.thresholds.at(0);
  EXPECT_NEAR(th.tau_pos, 7.3, 1e-12);
  EXPECT_NEAR(th.tau_neg, 3.7, 1e-12);
  EXPECT_EQ(labels.condition.at("demo_0"),
            (std::vector<int16_t>{kNeg, kNeg, kNeg, kNone, kNone, kNone, kNone, kPos, kPos, kPos}));
  EXPECT_EQ(th.frames, 10);
  EXPECT_EQ(th.positives, 3);
  EXPECT_EQ(th.negatives, 3);
}

// Thresholds are per task: each task's quantiles use only its own frames (all of them,
// demonstrations and failures included).
TEST(AssignConditions, ThresholdsAreTaskWise) {
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 1.0);
  std::vector<EpisodeCredit> episodes;
  std::map<int64_t, std::vector<double>> by_task;
  for (int e = 0; e < 9; ++e) {
    const int64_t task = e % 3;
    std::vector<double> credit(7 + e);
    for (auto& s : credit) s = noise(rng) + 5.0 * static_cast<double>(task);
    by_task[task].insert(by_task[task].end(), credit.begin(), credit.end());
    const auto source = e == 0 ? EpisodeSource::kDemo : EpisodeSource::kRollout;
    episodes.push_back(make_episode("demo_" + std::to_string(e), task, e % 2 == 0, source, credit));
  }
  CreditConfig config;
  config.q_pos = 0.25;
  config.q_neg = 0.4;
  const auto labels = assign_conditions(episodes, config);
  ASSERT_EQ(labels.thresholds.size(), 3u);
  for (const auto& [task, all] : by_task) {
    EXPECT_DOUBLE_EQ(labels.thresholds.at(task).tau_pos, linear_quantile(all, 0.75));
    EXPECT_DOUBLE_EQ(labels.thresholds.at(task).tau_neg, linear_quantile(all, 0.4));
    EXPECT_EQ(labels.thresholds.at(task).frames, static_cast<int64_t>(all.size()));
  }
}

// Protection, worked example (q_pos = q_neg = 0.3, rho_fail = 0.6):
//   successful rollout S: credits 1..10; failed rollout F: 17, 20, 0, 18, 0, 19, 0, 0, 0, 0.
//   All 20 credits sorted: 0 x6, 1..10, 17, 18, 19, 20.
//   tau_pos = Q(0.7): h = 19 * 0.7 = 13.3 -> 8 + 0.3 * (9 - 8) = 8.3; S positives: 9, 10 (P = 2).
//   tau_neg = Q(0.3): h = 5.7 -> 0 + 0.7 * (1 - 0) = 0.7; F's zeros are negative, S's 1 is not.
//   F candidates 20, 19, 18, 17; cap F <= 0.6 (2 + F) <=> F <= 3 (equality at 3): 20, 19, 18 kept
//   in descending order although 17 comes first in time; 17 becomes none.
TEST(AssignConditions, FailedCandidatesCappedInDescendingOrder) {
  CreditConfig config;
  config.rho_fail = 0.6;
  const auto labels = assign_conditions(
      {make_episode("demo_0", 4, true, EpisodeSource::kRollout, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}),
       make_episode("demo_1", 4, false, EpisodeSource::kRollout, {17, 20, 0, 18, 0, 19, 0, 0, 0, 0})},
      config);
  const auto& th = labels.thresholds.at(4);
  EXPECT_NEAR(th.tau_pos, 8.3, 1e-12);
  EXPECT_NEAR(th.tau_neg, 0.7, 1e-12);
  EXPECT_EQ(labels.condition.at("demo_0"),
            (std::vector<int16_t>{kNone, kNone, kNone, kNone, kNone, kNone, kNone, kNone, kPos, kPos}));
  EXPECT_EQ(labels.condition.at("demo_1"),
            (std::vector<int16_t>{kNone, kPos, kNeg, kPos, kNeg, kPos, kNeg, kNeg, kNeg, kNeg}));
  EXPECT_EQ(th.failed_positive_candidates, 4);
  EXPECT_EQ(th.failed_positives_kept, 3);
  EXPECT_EQ(th.positives, 5);
  EXPECT_EQ(th.negatives, 6);
  // rho_fail = 0.5: F <= 0.5 (2 + F) <=> F <= 2; rho_fail = 0: none; rho_fail = 1: all four.
  config.rho_fail = 0.5;
  EXPECT_EQ(assign_conditions({make_episode("a", 4, true, EpisodeSource::kRollout, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}),
                               make_episode("b", 4, false, EpisodeSource::kRollout, {17, 20, 0, 18, 0, 19, 0, 0, 0, 0})},
                              config)
                .condition.at("b"),
            (std::vector<int16_t>{kNone, kPos, kNeg, kNone, kNeg, kPos, kNeg, kNeg, kNeg, kNeg}));
  config.rho_fail = 0.0;
  EXPECT_EQ(assign_conditions({make_episode("a", 4, true, EpisodeSource::kRollout, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}),
                               make_episode("b", 4, false, EpisodeSource::kRollout, {17, 20, 0, 18, 0, 19, 0, 0, 0, 0})},
                              config)
                .thresholds.at(4)
                .failed_positives_kept,
            0);
  config.rho_fail = 1.0;
  EXPECT_EQ(assign_conditions({make_episode("a", 4, true, EpisodeSource::kRollout, {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}),
                               make_episode("b", 4, false, EpisodeSource::kRollout, {17, 20, 0, 18, 0, 19, 0, 0, 0, 0})},
                              config)
                .thresholds.at(4)
                .failed_positives_kept,
            4);
}

// The cap on random data: F is the largest count with F <= rho (P + F), and every kept failed
// positive has credit at least that of every dropped candidate.
TEST(AssignConditions, CapRespectedAndMaximalOnRandomData) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> uniform(-3.0, 3.0);
  for (double rho : {0.05, 0.2, 0.3, 0.45}) {
    std::vector<EpisodeCredit> episodes;
    for (int e = 0; e < 12; ++e) {
      std::vector<double> credit(15 + 3 * e);
      // Failed episodes a little better on average, so that the cap binds.
      for (auto& s : credit) s = uniform(rng) + (e % 3 == 0 ? 0.0 : 1.0);
      const bool success = e % 3 == 0;
      const auto source = e == 0 ? EpisodeSource::kDemo : EpisodeSource::kRollout;
      episodes.push_back(make_episode("demo_" + std::to_string(e), 0, success, source, credit));
    }
    CreditConfig config;
    config.rho_fail = rho;
    const auto labels = assign_conditions(episodes, config);
    const auto& th = labels.thresholds.at(0);
    int64_t non_failed_pos = 0, failed_pos = 0, candidates = 0;
    double min_kept = INFINITY, max_dropped = -INFINITY;
    for (const auto& e : episodes) {
      const auto& cond = labels.condition.at(e.name);
      for (size_t t = 0; t < e.credit.size(); ++t) {
        const bool failed = !e.info.success && e.info.source != EpisodeSource::kDemo;
        if (!failed) {
          non_failed_pos += cond[t] == kPos;
          continue;
        }
        if (e.credit[t] >= th.tau_pos) {
          ++candidates;
          if (cond[t] == kPos) {
            ++failed_pos;
            min_kept = std::min(min_kept, e.credit[t]);
          } else {
            EXPECT_EQ(cond[t], kNone);  // dropped candidates are none, never negative
            max_dropped = std::max(max_dropped, e.credit[t]);
          }
        } else {
          EXPECT_NE(cond[t], kPos);
        }
      }
    }
    EXPECT_EQ(failed_pos, th.failed_positives_kept);
    EXPECT_EQ(candidates, th.failed_positive_candidates);
    EXPECT_LE(static_cast<double>(failed_pos), rho * static_cast<double>(non_failed_pos + failed_pos) + 1e-9);
    ASSERT_LT(failed_pos, candidates) << "the test data should make the cap bind, rho " << rho;
    EXPECT_GT(static_cast<double>(failed_pos + 1), rho * static_cast<double>(non_failed_pos + failed_pos + 1));
    if (failed_pos > 0) {
      EXPECT_GE(min_kept, max_dropped);
    }
    EXPECT_EQ(th.positives, non_failed_pos + failed_pos);
  }
}

// Ties among failed candidates are broken by input order, then frame: deterministic.
TEST(AssignConditions, TiesBrokenByInputOrder) {
  CreditConfig config;
  config.rho_fail = 0.5;  // P = 1 (the success's top frame) -> F <= 1
  const auto labels = assign_conditions({make_episode("s", 0, true, EpisodeSource::kRollout, {0, 0, 0, 0, 9}),
                                         make_episode("f1", 0, false, EpisodeSource::kRollout, {9, 0}),
                                         make_episode("f2", 0, false, EpisodeSource::kRollout, {9, 9})},
                                        config);
  EXPECT_EQ(labels.thresholds.at(0).failed_positives_kept, 1);
  EXPECT_EQ(labels.condition.at("f1")[0], kPos);
  EXPECT_EQ(labels.condition.at("f2"), (std::vector<int16_t>{kNone, kNone}));
}

// Expert demonstrations are positive on every frame, whatever their credit, even a failed one;
// they count among the non-failed positives for the cap. With demos_positive off they are
// labelled like any other episode.
TEST(AssignConditions, DemonstrationsForcedPositive) {
  std::vector<EpisodeCredit> episodes = {
      make_episode("demo_0", 0, true, EpisodeSource::kDemo, {-5, -4, 10}),
      make_episode("demo_1", 0, false, EpisodeSource::kDemo, {-6, 0}),
      make_episode("demo_2", 0, true, EpisodeSource::kRollout, {1, 2, 3, 4, 5, 6, 7, 8}),
  };
  const auto labels = assign_conditions(episodes, {});
  EXPECT_EQ(labels.condition.at("demo_0"), (std::vector<int16_t>{kPos, kPos, kPos}));
  EXPECT_EQ(labels.condition.at("demo_1"), (std::vector<int16_t>{kPos, kPos}));
  const auto& th = labels.thresholds.at(0);
  EXPECT_EQ(th.demo_frames, 5);
  EXPECT_EQ(th.demo_frames_forced_positive, 4);  // -5, -4, -6, 0 are below tau_pos; 10 is not
  CreditConfig off;
  off.demos_positive = false;
  const auto plain = assign_conditions(episodes, off);
  EXPECT_EQ(plain.condition.at("demo_0"), (std::vector<int16_t>{kNeg, kNeg, kPos}));
  EXPECT_EQ(plain.condition.at("demo_1")[0], kNeg);
  EXPECT_EQ(plain.thresholds.at(0).demo_frames_forced_positive, 0);
}

// --- The shift property (see credit_labels.h) ---

std::vector<double> dyadic_costs(std::mt19937& rng, int length) {
  // Multiples of 1/8: sums and differences of them are exact in double, so equalities below
  // are exact, not approximate.
  std::uniform_int_distribution<int> eighths(0, 800);
  std::vector<double> c(static_cast<size_t>(length));
  for (auto& x : c) x = eighths(rng) / 8.0;
  return c;
}

// C_hat + kappa with the terminal cost fixed: interior frames (t + H < T) shift by exactly
// (1 - gamma^H) kappa; the last min(H, T) frames, whose window ends on the unshifted terminal
// cost, shift by kappa.
TEST(ShiftProperty, InteriorByOneMinusGammaHEndByKappa) {
  std::mt19937 rng(17);
  const int H = 5;
  for (double gamma : {1.0, 0.9, 0.5}) {
    for (bool success : {true, false}) {
      for (int T : {3, 5, 6, 30}) {
        const auto c = dyadic_costs(rng, T);
        const double kappa = 3.25;
        std::vector<double> shifted = c;
        for (auto& x : shifted) x += kappa;
        const auto s = credit_scores(c, success, 40.0, gamma, H);
        const auto s2 = credit_scores(shifted, success, 40.0, gamma, H);
        for (int t = 0; t < T; ++t) {
          const double expected = t + H < T ? (1.0 - std::pow(gamma, H)) * kappa : kappa;
          EXPECT_NEAR(s2[t] - s[t], expected, 1e-9) << "gamma " << gamma << " T " << T << " t " << t;
          if (gamma == 1.0 && t + H < T) {
            EXPECT_EQ(s2[t], s[t]);  // exactly unchanged
          }
        }
      }
    }
  }
}

// Shifting the terminal cost along with C_hat (the whole cost scale): every frame shifts by
// (1 - gamma^k) kappa, k = min(H, T - t); with gamma = 1 the credits, and so the conditions, are
// exactly unchanged.
TEST(ShiftProperty, WholeScaleShiftLeavesConditionsUnchangedAtGammaOne) {
  std::mt19937 rng(23);
  const int H = 4;
  const double kappa = -6.5, c_fail = 60.0;
  std::vector<EpisodeCredit> original, shifted;
  for (int e = 0; e < 10; ++e) {
    const int T = 3 + 4 * e;
    const bool success = e % 2 == 0;
    const auto c = dyadic_costs(rng, T);
    std::vector<double> c2 = c;
    for (auto& x : c2) x += kappa;
    const double term = terminal_cost(success, c_fail);
    const auto s = credit_scores_from_terminal(c, term, 1.0, H);
    const auto s2 = credit_scores_from_terminal(c2, term + kappa, 1.0, H);
    EXPECT_EQ(s, s2);
    // gamma < 1: the shift depends only on the distance to the end.
    const auto g = credit_scores_from_terminal(c, term, 0.9, H);
    const auto g2 = credit_scores_from_terminal(c2, term + kappa, 0.9, H);
    for (int t = 0; t < T; ++t) {
      const int k = std::min(H, T - t);
      EXPECT_NEAR(g2[t] - g[t], (1.0 - std::pow(0.9, k)) * kappa, 1e-9);
    }
    const auto source = e == 0 ? EpisodeSource::kDemo : EpisodeSource::kRollout;
    original.push_back(make_episode("demo_" + std::to_string(e), e % 2, success, source, s));
    shifted.push_back(make_episode("demo_" + std::to_string(e), e % 2, success, source, s2));
  }
  EXPECT_EQ(assign_conditions(original, {}).condition, assign_conditions(shifted, {}).condition);
}

// Task-wise quantile thresholds move with a task-wise constant: adding a different constant to
// every credit of each task changes no condition (the interior shift (1 - gamma^H) kappa of the
// first test is such a constant).
TEST(ShiftProperty, TaskWiseConstantChangesNoCondition) {
  std::mt19937 rng(29);
  std::uniform_int_distribution<int> sixty_fourths(-640, 640);
  const double constant_by_task[3] = {0.75, -12.5, 1.0 - std::pow(0.5, 4)};
  std::vector<EpisodeCredit> original, shifted;
  for (int e = 0; e < 15; ++e) {
    const int64_t task = e % 3;
    std::vector<double> s(static_cast<size_t>(5 + e));
    for (auto& x : s) x = sixty_fourths(rng) / 64.0;
    std::vector<double> s2 = s;
    for (auto& x : s2) x += constant_by_task[task];
    const bool success = e % 4 != 1;
    const auto source = e < 3 ? EpisodeSource::kDemo : EpisodeSource::kRollout;
    original.push_back(make_episode("demo_" + std::to_string(e), task, success, source, s));
    shifted.push_back(make_episode("demo_" + std::to_string(e), task, success, source, s2));
  }
  const auto a = assign_conditions(original, {});
  const auto b = assign_conditions(shifted, {});
  EXPECT_EQ(a.condition, b.condition);
  for (int64_t task = 0; task < 3; ++task) {
    EXPECT_NEAR(b.thresholds.at(task).tau_pos - a.thresholds.at(task).tau_pos, constant_by_task[task], 1e-12);
    EXPECT_NEAR(b.thresholds.at(task).tau_neg - a.thresholds.at(task).tau_neg, constant_by_task[task], 1e-12);
    EXPECT_EQ(a.thresholds.at(task).positives, b.thresholds.at(task).positives);
  }
}

// With gamma = 1 and the terminal cost fixed, the shift is not harmless near the end: the last H
// frames move by kappa while the rest stay, so their conditions can change. A concrete case:
// one successful rollout, C_hat = target (all credits 0); kappa = 1 lifts only the last H = 2
// frames to credit 1, which are then the task's top frames and become positive.
TEST(ShiftProperty, EndFramesCanChangeWhenTerminalIsFixed) {
  const auto y = remaining_cost_targets(10, true, 1.0, 0.0);
  std::vector<double> shifted = y;
  for (auto& x : shifted) x += 1.0;
  const auto s = credit_scores(y, true, 0.0, 1.0, 2);
  const auto s2 = credit_scores(shifted, true, 0.0, 1.0, 2);
  for (int t = 0; t < 8; ++t) EXPECT_EQ(s2[t], 0.0);
  EXPECT_EQ(s2[8], 1.0);
  EXPECT_EQ(s2[9], 1.0);
  CreditConfig config;
  config.q_pos = 0.2;  // tau_pos = Q(0.8) of {0 x8, 1, 1} = 0.2 -> the last two frames only
  const auto before = assign_conditions({make_episode("demo_0", 0, true, EpisodeSource::kRollout, s)}, config);
  const auto after = assign_conditions({make_episode("demo_0", 0, true, EpisodeSource::kRollout, s2)}, config);
  EXPECT_EQ(before.condition.at("demo_0")[9], kPos);  // all tied at 0: every frame >= tau_pos = 0
  EXPECT_EQ(before.condition.at("demo_0")[0], kPos);
  // after: tau_pos = Q(0.8) = 0.2, tau_neg = Q(0.3) = 0, so the eight interior frames at 0 turn negative.
  for (int t = 0; t < 8; ++t) EXPECT_EQ(after.condition.at("demo_0")[t], kNeg);
  EXPECT_EQ(after.condition.at("demo_0")[8], kPos);
  EXPECT_EQ(after.condition.at("demo_0")[9], kPos);
}

TEST(AssignConditions, ThresholdsJson) {
  const auto labels = assign_conditions({make_episode("demo_0", 3, true, EpisodeSource::kRollout, {1, 2, 3, 4, 5}),
                                         make_episode("demo_1", 7, false, EpisodeSource::kRollout, {5, 4})},
                                        {});
  const auto j = nlohmann::json::parse(labels.thresholds_json());
  EXPECT_EQ(j.at("config").at("horizon").get<int>(), 10);
  EXPECT_DOUBLE_EQ(j.at("config").at("rho_fail").get<double>(), 0.3);
  EXPECT_DOUBLE_EQ(j.at("tasks").at("3").at("tau_pos").get<double>(), labels.thresholds.at(3).tau_pos);
  EXPECT_DOUBLE_EQ(j.at("tasks").at("3").at("tau_neg").get<double>(), labels.thresholds.at(3).tau_neg);
  EXPECT_EQ(j.at("tasks").at("7").at("frames").get<int>(), 2);
  EXPECT_EQ(j.at("tasks").at("7").at("failed_positive_candidates").get<int>(),
            labels.thresholds.at(7).failed_positive_candidates);
}

TEST(AssignConditions, BadInput) {
  const auto ok = make_episode("demo_0", 0, true, EpisodeSource::kRollout, {1, 2, 3});
  EXPECT_THROW(assign_conditions({ok, ok}, {}), Error);  // duplicate name
  auto nan = make_episode("demo_1", 0, true, EpisodeSource::kRollout, {1, NAN});
  EXPECT_THROW(assign_conditions({nan}, {}), Error);
  auto wrong_length = ok;
  wrong_length.info.num_samples = 4;
  EXPECT_THROW(assign_conditions({wrong_length}, {}), Error);
  CreditConfig bad;
  bad.q_pos = 0.0;
  EXPECT_THROW(assign_conditions({ok}, bad), Error);
  bad = {};
  bad.q_neg = 1.0;
  EXPECT_THROW(assign_conditions({ok}, bad), Error);
  bad = {};
  bad.rho_fail = 1.5;
  EXPECT_THROW(assign_conditions({ok}, bad), Error);
  bad = {};
  bad.horizon = 0;
  EXPECT_THROW(assign_conditions({ok}, bad), Error);
  try {
    assign_conditions({nan}, {});
  } catch (const Error& e) {
    EXPECT_EQ(e.context().episode, "demo_1");
  }
}

// A time-limited failure that stalls at the end. The critic (time-unaware) predicts the same
// cost for the stalled state on every frame, above the realised k + C_fail; the paper's
// terminal bootstrap makes those stalls the best frames of the task. Worked by hand, H = 2,
// gamma = 1, C_fail = 100: a success whose cost falls by 1 per step (credit 0 on every frame
// but its last, which ends on c_term = 0), and a failure of 6 frames whose cost is 120 flat.
struct StallCase {
  std::vector<double> success_cost = {6, 5, 4, 3, 2, 1};
  std::vector<double> failure_cost = std::vector<double>(6, 120.0);
  CreditConfig config;
  StallCase() {
    config.horizon = 2;
    config.q_pos = 0.3;
    config.q_neg = 0.3;
    config.rho_fail = 1.0;  // no cap: what the credit says is what the labels say
  }
  CreditLabels label(FailureEnd end) {
    config.failure_end = end;
    const auto s = episode_credit(success_cost, true, 100.0, 1.0, config);
    const auto f = episode_credit(failure_cost, false, 100.0, 1.0, config);
    return assign_conditions({make_episode("ok", 0, true, EpisodeSource::kRollout, s),
                              make_episode("stall", 0, false, EpisodeSource::kRollout, f)},
                             config);
  }
};

TEST(FailureEnd, TerminalBootstrapTeachesTheStallAsGood) {
  StallCase c;
  c.config.failure_end = FailureEnd::kTerminal;
  // Last two frames of the failure: 120 - (2 + 100) = 18 and 120 - (1 + 100) = 19; inside: 120 - 2 - 120 = -2.
  expect_all_near(episode_credit(c.failure_cost, false, 100.0, 1.0, c.config), {-2, -2, -2, -2, 18, 19}, 1e-12);
  const CreditLabels l = c.label(FailureEnd::kTerminal);
  EXPECT_EQ(l.condition.at("stall")[4], kPos);
  EXPECT_EQ(l.condition.at("stall")[5], kPos);
  EXPECT_EQ(l.thresholds.at(0).failed_tail_frames, 2);
  EXPECT_EQ(l.thresholds.at(0).failed_tail_positives, 2);
}

TEST(FailureEnd, TruncatedBootstrapsFromTheLastFrameAfterTheFullWindow) {
  StallCase c;
  c.config.failure_end = FailureEnd::kTruncated;
  // Past the cut the state stays put: every stalled frame is 120 - (2 + 120) = -2, the tail too.
  expect_all_near(episode_credit(c.failure_cost, false, 100.0, 1.0, c.config), std::vector<double>(6, -2.0), 1e-12);
  // A success keeps the paper's credit: its end is a true terminal state.
  expect_all_near(episode_credit(c.success_cost, true, 100.0, 1.0, c.config),
                  credit_scores(c.success_cost, true, 100.0, 1.0, 2), 0.0);
  // With gamma < 1 the window is discounted as eq (10) is: 120 - (1 + 0.9) - 0.81 * 120.
  const auto g = episode_credit(c.failure_cost, false, 100.0, 0.9, c.config);
  EXPECT_NEAR(g[5], 120 - 1.9 - 0.81 * 120, 1e-12);
  const CreditLabels l = c.label(FailureEnd::kTruncated);
  EXPECT_EQ(l.thresholds.at(0).failed_tail_positives, 0);
  EXPECT_NE(l.condition.at("stall")[5], kPos);
}

TEST(FailureEnd, ExcludedLeavesTheTailWithoutConditionAndOutOfTheThresholds) {
  StallCase c;
  const CreditLabels l = c.label(FailureEnd::kExcluded);
  EXPECT_EQ(l.condition.at("stall")[4], kNone);
  EXPECT_EQ(l.condition.at("stall")[5], kNone);
  EXPECT_EQ(l.thresholds.at(0).failed_tail_positives, 0);
  EXPECT_EQ(l.thresholds.at(0).frames, 12 - 2);  // the two tail frames are not in the quantiles
  // A failure no longer than H leaves nothing to label, and nothing breaks.
  c.config.failure_end = FailureEnd::kExcluded;
  const CreditLabels short_only =
      assign_conditions({make_episode("short", 1, false, EpisodeSource::kRollout, {1.0, 2.0})}, c.config);
  EXPECT_EQ(short_only.condition.at("short"), (std::vector<int16_t>{kNone, kNone}));
}

// Random failures of random length under either fix: a failure's last H frames are never
// positive when the critic's cost is flat there (a stall), whatever comes before.
TEST(FailureEnd, StallsAtTheEndAreNeverPositiveUnderEitherFix) {
  std::mt19937_64 gen(5);
  for (FailureEnd end : {FailureEnd::kTruncated, FailureEnd::kExcluded}) {
    for (int trial = 0; trial < 50; ++trial) {
      CreditConfig config;
      config.horizon = 1 + static_cast<int>(gen() % 10);
      config.rho_fail = 1.0;
      config.failure_end = end;
      std::vector<EpisodeCredit> episodes;
      for (int e = 0; e < 4; ++e) {
        // Long enough that the stalled frames are well under the top q_pos of the task.
        const int64_t T = config.horizon + 41 + static_cast<int64_t>(gen() % 30);
        std::vector<double> cost(static_cast<size_t>(T));
        double c = 300.0;
        for (int64_t t = 0; t < T; ++t) {
          if (t < T - config.horizon) c -= std::uniform_real_distribution<double>(0.5, 3.0)(gen);  // progress
          cost[static_cast<size_t>(t)] = c;  // flat over the last H + 1 frames: a stall
        }
        const bool success = e == 0;
        episodes.push_back(make_episode("e" + std::to_string(e), 0, success, EpisodeSource::kRollout,
                                        episode_credit(cost, success, 200.0, 1.0, config)));
      }
      const CreditLabels l = assign_conditions(episodes, config);
      EXPECT_EQ(l.thresholds.at(0).failed_tail_positives, 0) << failure_end_name(end) << " trial " << trial;
    }
  }
}

TEST(FailureEnd, NamesRoundTripAndUnknownIsAnError) {
  for (FailureEnd end : {FailureEnd::kTerminal, FailureEnd::kTruncated, FailureEnd::kExcluded}) {
    EXPECT_EQ(parse_failure_end(failure_end_name(end)), end);
  }
  EXPECT_THROW(parse_failure_end("cut"), Error);
}

// credit_window and credit_score are eq (10) for every caller: they equal a literal window sum.
TEST(CreditScores, OneFrameFormulaIsTheLiteralWindowSum) {
  std::mt19937_64 gen(3);
  for (int trial = 0; trial < 200; ++trial) {
    const int64_t T = 1 + static_cast<int64_t>(gen() % 40);
    const int H = 1 + static_cast<int>(gen() % 12);
    const double gamma = trial % 2 ? 1.0 : 0.97;
    std::vector<double> cost(static_cast<size_t>(T));
    for (double& c : cost) c = std::uniform_real_distribution<double>(0.0, 500.0)(gen);
    const double c_term = trial % 3 ? 0.0 : 350.0;
    const auto s = credit_scores_from_terminal(cost, c_term, gamma, H);
    for (int64_t t = 0; t < T; ++t) {
      double window = 0.0, g = 1.0;
      int64_t i = t;
      for (; i < std::min<int64_t>(T, t + H); ++i, g *= gamma) window += g;
      window += g * (i < T ? cost[static_cast<size_t>(i)] : c_term);
      EXPECT_NEAR(s[static_cast<size_t>(t)], cost[static_cast<size_t>(t)] - window, 1e-9);
    }
  }
}

}  // namespace
}  // namespace pace

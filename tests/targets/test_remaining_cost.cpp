#include "targets/remaining_cost.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"

namespace pace {
namespace {

TEST(RemainingCost, SuccessWithoutDiscountCountsStepsLeft) {
  // gamma = 1, success: y_t = T - t (the geometric series degenerates to a count).
  auto y = remaining_cost_targets(5, true, 1.0, 300.0);
  EXPECT_EQ(y, (std::vector<double>{5, 4, 3, 2, 1}));
}

TEST(RemainingCost, FailureIncludesAccumulatedCostAndPenalty) {
  // gamma = 1, failure: y_t = (T - t) + C_fail; the last frame is 1 + C_fail.
  auto y = remaining_cost_targets(4, false, 1.0, 100.0);
  EXPECT_EQ(y, (std::vector<double>{104, 103, 102, 101}));
}

TEST(RemainingCost, DiscountedClosedForm) {
  // y_t = (1 - g^(T-t)) / (1 - g) + g^(T-t) c_term, eq (2) summed in closed form.
  const double g = 0.9, c_fail = 50.0;
  const int64_t T = 30;
  for (bool success : {true, false}) {
    auto y = remaining_cost_targets(T, success, g, c_fail);
    for (int64_t t = 0; t < T; ++t) {
      double n = static_cast<double>(T - t);
      double expected = (1.0 - std::pow(g, n)) / (1.0 - g) + std::pow(g, n) * (success ? 0.0 : c_fail);
      EXPECT_NEAR(y[t], expected, 1e-9) << "t=" << t << " success=" << success;
    }
    EXPECT_NEAR(y.back(), 1.0 + g * (success ? 0.0 : c_fail), 1e-12);
  }
}

TEST(RemainingCost, TerminalCostIsEquationOne) {
  EXPECT_EQ(terminal_cost(true, 520), 0.0);
  EXPECT_EQ(terminal_cost(false, 520), 520.0);
}

TEST(RemainingCost, CFailDefaultsToTheStepLimit) {
  EpisodeInfo info;
  info.step_limit = 520;
  EXPECT_EQ(resolve_c_fail(CostConfig{}, info), 520.0);
  CostConfig config;
  config.c_fail = 300;
  EXPECT_EQ(resolve_c_fail(config, info), 300.0);
  info.step_limit = 0;
  info.task_name = "KITCHEN_SCENE3";
  info.task_id = 4;
  info.name = "demo_2";
  try {
    resolve_c_fail(CostConfig{}, info);
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(),
                 "demo_2:step_limit: unknown task 'KITCHEN_SCENE3' (task_id 4): no step limit to default C_fail to; "
                 "pass --c-fail");
  }
}

TEST(RemainingCost, MaximumIsAFailureAtTheLimit) {
  EXPECT_DOUBLE_EQ(max_remaining_cost(520, 1.0, 520.0), 1040.0);
  auto y = remaining_cost_targets(100, false, 0.95, 80.0);
  EXPECT_NEAR(max_remaining_cost(100, 0.95, 80.0), y.front(), 1e-9);
}

TEST(RemainingCost, RejectsBadArguments) {
  EXPECT_THROW(remaining_cost_targets(0, true, 1.0, 1.0), Error);
  EXPECT_THROW(remaining_cost_targets(5, true, 1.5, 1.0), Error);
  EXPECT_THROW(remaining_cost_targets(5, false, 1.0, -1.0), Error);
}

}  // namespace
}  // namespace pace

// The learning-rate schedules against their closed forms, computed here independently.
#include "nn/lr_schedule.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"

namespace pace::nn {
namespace {

TEST(LrSchedule, ConstantIsTheBaseRateAtEveryStep) {
  for (int step : {1, 7, 100}) EXPECT_EQ(scheduled_lr(LrSchedule::kConstant, 3e-4, step, 100, 10, 0.1), 3e-4);
}

TEST(LrSchedule, CosineStartsAtTheBaseRateAndEndsAtTheFloor) {
  const double base = 1e-3;
  EXPECT_DOUBLE_EQ(scheduled_lr(LrSchedule::kCosine, base, 1, 800, 0, 0.1), base);
  EXPECT_DOUBLE_EQ(scheduled_lr(LrSchedule::kCosine, base, 800, 800, 0, 0.1), 0.1 * base);
  // Halfway through the decay the cosine term is 1/2: min + (1 - min) / 2.
  EXPECT_NEAR(scheduled_lr(LrSchedule::kCosine, base, 401, 801, 0, 0.1), base * (0.1 + 0.9 * 0.5), 1e-15);
  // Step 200 of 801: t = 199/800, lr = base (0.2 + 0.8 (1 + cos(pi t)) / 2).
  const double t = 199.0 / 800.0;
  EXPECT_NEAR(scheduled_lr(LrSchedule::kCosine, base, 200, 801, 0, 0.2),
              base * (0.2 + 0.8 * 0.5 * (1.0 + std::cos(M_PI * t))), 1e-15);
  double previous = 1.0;
  for (int step = 1; step <= 800; ++step) {
    const double lr = scheduled_lr(LrSchedule::kCosine, base, step, 800, 0, 0.1);
    EXPECT_LE(lr, previous) << step;
    previous = lr;
  }
}

TEST(LrSchedule, WarmupRisesLinearlyThenTheCosineBegins) {
  const double base = 2.0;
  EXPECT_DOUBLE_EQ(scheduled_lr(LrSchedule::kCosine, base, 1, 100, 9, 0.0), 0.2);
  EXPECT_DOUBLE_EQ(scheduled_lr(LrSchedule::kCosine, base, 9, 100, 9, 0.0), 1.8);
  EXPECT_DOUBLE_EQ(scheduled_lr(LrSchedule::kCosine, base, 10, 100, 9, 0.0), base);
  EXPECT_NEAR(scheduled_lr(LrSchedule::kCosine, base, 100, 100, 9, 0.0), 0.0, 1e-15);
}

TEST(LrSchedule, DegenerateRunsStayFinite) {
  EXPECT_DOUBLE_EQ(scheduled_lr(LrSchedule::kCosine, 1.0, 1, 1, 0, 0.1), 1.0);
  // A warm-up longer than the run is cut to leave one step of decay.
  const double lr = scheduled_lr(LrSchedule::kCosine, 1.0, 5, 5, 50, 0.1);
  EXPECT_TRUE(std::isfinite(lr));
  EXPECT_GT(lr, 0.0);
}

TEST(LrSchedule, NamesRoundTripAndUnknownOnesAreRefused) {
  EXPECT_EQ(parse_lr_schedule(lr_schedule_name(LrSchedule::kCosine)), LrSchedule::kCosine);
  EXPECT_EQ(parse_lr_schedule("constant"), LrSchedule::kConstant);
  try {
    parse_lr_schedule("linear");
    FAIL() << "accepted an unknown schedule";
  } catch (const Error& e) {
    EXPECT_EQ(e.context().key, "lr_schedule");
    EXPECT_NE(e.message().find("valid: constant, cosine"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace pace::nn

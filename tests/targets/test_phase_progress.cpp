#include "targets/phase_progress.h"

#include <gtest/gtest.h>

#include <cmath>

namespace pace {
namespace {

TEST(PhaseProgress, ElapsedTimeWithinEachCompletedPhase) {
  std::vector<int16_t> phase = {0, 0, 0, 0, 1, 1, 2, 2, 2, 2};
  auto p = progress_labels(phase, true, {});
  std::vector<float> expected = {0.25f, 0.5f, 0.75f, 1.0f, 0.5f, 1.0f, 0.25f, 0.5f, 0.75f, 1.0f};
  ASSERT_EQ(p.size(), expected.size());
  for (size_t t = 0; t < p.size(); ++t) EXPECT_FLOAT_EQ(p[t], expected[t]) << t;
}

TEST(PhaseProgress, FinalPhaseOfAFailureUsesTheExternalEstimateOrNothing) {
  std::vector<int16_t> phase = {0, 0, 1, 1, 1};
  auto without = progress_labels(phase, false, {});
  EXPECT_FLOAT_EQ(without[1], 1.0f);
  EXPECT_TRUE(std::isnan(without[2]) && std::isnan(without[4]));
  std::vector<float> external = {0.9f, 0.9f, 0.1f, 0.2f, 0.3f};
  auto with = progress_labels(phase, false, external);
  EXPECT_FLOAT_EQ(with[0], 0.5f);  // completed phases still use elapsed time
  EXPECT_FLOAT_EQ(with[4], 0.3f);
}

TEST(PhaseProgress, UnknownPhaseHasUnknownProgress) {
  auto p = progress_labels({-1, -1, 0, 0}, true, {});
  EXPECT_TRUE(std::isnan(p[0]));
  EXPECT_FLOAT_EQ(p[3], 1.0f);
}

TEST(PhaseProgress, RegressionStartsANewSegment) {
  // 0 -> 1 -> 0 (a slip undoes progress) -> 1
  auto p = progress_labels({0, 0, 1, 0, 1, 1}, true, {});
  EXPECT_FLOAT_EQ(p[2], 1.0f);
  EXPECT_FLOAT_EQ(p[3], 1.0f);
  EXPECT_FLOAT_EQ(p[4], 0.5f);
}

TEST(PhaseProgress, TransitionsAndBoundaryFrames) {
  std::vector<int16_t> phase(40, 0);
  for (size_t t = 15; t < 40; ++t) phase[t] = 1;
  EXPECT_EQ(phase_transitions(phase), std::vector<int64_t>{15});
  auto mask = boundary_mask(phase, 10);
  int count = 0;
  for (size_t t = 0; t < mask.size(); ++t) {
    count += mask[t];
    EXPECT_EQ(mask[t], t >= 5 && t <= 25) << t;
  }
  EXPECT_EQ(count, 21);
  EXPECT_TRUE(phase_transitions({-1, 0, 0}).empty());
}

}  // namespace
}  // namespace pace

#include "core/progress.h"

#include <gtest/gtest.h>

namespace pace {
namespace {

TEST(Progress, FormatsDurations) {
  EXPECT_EQ(format_duration(0), "00:00");
  EXPECT_EQ(format_duration(61.4), "01:01");
  EXPECT_EQ(format_duration(3 * 3600 + 25 * 60), "3h25m");
  EXPECT_EQ(format_duration(-5), "00:00");
}

TEST(Progress, PrintsDecilesWhenNotATerminal) {
  testing::internal::CaptureStderr();
  {
    ProgressBar bar("collect", 10);
    for (int i = 0; i < 10; ++i) bar.advance();
  }
  std::string out = testing::internal::GetCapturedStderr();
  EXPECT_NE(out.find("collect"), std::string::npos);
  EXPECT_NE(out.find("100%"), std::string::npos);
  EXPECT_NE(out.find("10/10"), std::string::npos);
}

TEST(Progress, DisabledPrintsNothing) {
  testing::internal::CaptureStderr();
  {
    ProgressBar bar("quiet", 3, false);
    bar.advance(3);
  }
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "");
}

}  // namespace
}  // namespace pace

// core/json_number.h: the one way pace's reports write a double, null when it is not finite.
#include "core/json_number.h"

#include <gtest/gtest.h>

#include <limits>

namespace pace {
namespace {

TEST(JsonNumber, FiniteValuesAreNumbersAndTheRestNull) {
  EXPECT_EQ(json_number(0.25).dump(), "0.25");
  EXPECT_EQ(json_number(-3.0).dump(), "-3.0");
  EXPECT_TRUE(json_number(std::numeric_limits<double>::quiet_NaN()).is_null());
  EXPECT_TRUE(json_number(std::numeric_limits<double>::infinity()).is_null());
  EXPECT_TRUE(json_number(-std::numeric_limits<double>::infinity()).is_null());
  // What a report holds parses back: {"mae": null} is valid JSON, a NaN would not be.
  const nlohmann::json report{{"mae", json_number(std::nan(""))}, {"sr", json_number(0.5)}};
  const nlohmann::json back = nlohmann::json::parse(report.dump());
  EXPECT_TRUE(back.at("mae").is_null());
  EXPECT_DOUBLE_EQ(back.at("sr").get<double>(), 0.5);
}

}  // namespace
}  // namespace pace

#pragma once
// A double as a JSON value for pace's reports: NaN and the infinities (a metric with nothing to
// measure) become null, the one JSON value that says "no number".
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

namespace pace {

// A metric's "no number" (nothing to measure), which json_number writes as null.
inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

inline nlohmann::json json_number(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

}  // namespace pace

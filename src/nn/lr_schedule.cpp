#include "nn/lr_schedule.h"

#include <algorithm>
#include <cmath>

#include "core/enum_names.h"

namespace pace::nn {

namespace {
const EnumNames<LrSchedule> kScheduleNames = {
    {LrSchedule::kConstant, "constant"},
    {LrSchedule::kCosine, "cosine"},
};
}  // namespace

std::string lr_schedule_name(LrSchedule schedule) { return enum_name(kScheduleNames, schedule); }

LrSchedule parse_lr_schedule(const std::string& name) {
  return parse_enum_name(kScheduleNames, name, "learning-rate schedule", "lr_schedule");
}

double scheduled_lr(LrSchedule schedule, double base_lr, int step, int total, int warmup, double min_ratio) {
  if (schedule == LrSchedule::kConstant) return base_lr;
  warmup = std::clamp(warmup, 0, std::max(total - 1, 0));
  if (step <= warmup) return base_lr * static_cast<double>(step) / static_cast<double>(warmup + 1);
  const int decay_steps = total - warmup;
  if (decay_steps <= 1) return base_lr;
  // 0 at the first step after the warm-up, 1 at the last.
  const double t = static_cast<double>(std::min(step, total) - warmup - 1) / static_cast<double>(decay_steps - 1);
  const double pi = std::acos(-1.0);
  return base_lr * (min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + std::cos(pi * t)));
}

}  // namespace pace::nn

#pragma once
// The learning rate of optimiser step `step` (1-based) of `total`: constant, or a linear
// warm-up over `warmup` steps followed by a cosine decay to `min_ratio` x the base rate at
// the last step (openpi's CosineDecaySchedule: warm-up, then cosine down to a floor).
// Torch-free: configs name a schedule without pulling in LibTorch.
#include <string>

namespace pace::nn {

enum class LrSchedule { kConstant, kCosine };

std::string lr_schedule_name(LrSchedule schedule);        // "constant", "cosine"
LrSchedule parse_lr_schedule(const std::string& name);    // pace::Error naming the key "lr_schedule"

double scheduled_lr(LrSchedule schedule, double base_lr, int step, int total, int warmup, double min_ratio);

}  // namespace pace::nn

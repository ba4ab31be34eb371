#pragma once
// Small helpers shared by the task folders' layouts.
#include "sim/task.h"

namespace pace::sim {

// nominal (x, y) plus a deterministic jitter of +-range per axis for initial state i.
inline Vec3 jittered(const std::string& task, int64_t init_state, int slot, double x, double y, double range,
                     double z = 0.0) {
  return {x + range * layout_jitter(task, init_state, 2 * slot), y + range * layout_jitter(task, init_state, 2 * slot + 1),
          z};
}

inline Vec3 on_table(const Vec3& xy, double half_height) { return {xy[0], xy[1], half_height}; }

}  // namespace pace::sim

#include "targets/phase_progress.h"

#include <algorithm>
#include <limits>

#include "core/error.h"

namespace pace {

std::vector<float> progress_labels(const std::vector<int16_t>& phase, bool success,
                                   const std::vector<float>& progress_external) {
  const size_t T = phase.size();
  if (!progress_external.empty() && progress_external.size() != T) {
    throw Error("progress_external has " + std::to_string(progress_external.size()) + " frames, phase has " +
                std::to_string(T));
  }
  const float unknown = std::numeric_limits<float>::quiet_NaN();
  std::vector<float> progress(T, unknown);
  size_t start = 0;
  while (start < T) {
    size_t end = start;
    while (end < T && phase[end] == phase[start]) ++end;  // segment [start, end)
    const bool known_phase = phase[start] >= 0;
    const bool final_incomplete = (end == T) && !success;
    if (known_phase && final_incomplete) {
      // Elapsed time says nothing about how far a phase that never finished got.
      if (!progress_external.empty()) {
        for (size_t t = start; t < end; ++t) progress[t] = progress_external[t];
      }
    } else if (known_phase) {
      const double n = static_cast<double>(end - start);
      for (size_t t = start; t < end; ++t) progress[t] = static_cast<float>((t - start + 1) / n);
    }
    start = end;
  }
  return progress;
}

std::vector<int64_t> phase_transitions(const std::vector<int16_t>& phase) {
  std::vector<int64_t> out;
  for (size_t t = 1; t < phase.size(); ++t) {
    if (phase[t] >= 0 && phase[t - 1] >= 0 && phase[t] != phase[t - 1]) out.push_back(static_cast<int64_t>(t));
  }
  return out;
}

std::vector<bool> boundary_mask(const std::vector<int16_t>& phase, int64_t radius) {
  const int64_t T = static_cast<int64_t>(phase.size());
  std::vector<bool> mask(phase.size(), false);
  for (int64_t t0 : phase_transitions(phase)) {
    // Frames within +-radius steps of the transition's first frame t0.
    for (int64_t t = std::max<int64_t>(0, t0 - radius); t <= std::min<int64_t>(T - 1, t0 + radius); ++t) {
      mask[static_cast<size_t>(t)] = true;
    }
  }
  return mask;
}

}  // namespace pace

#pragma once
// Small, fully populated episodes for tests, and a scratch directory per test program.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>

#include "data/episode.h"

namespace pace::testing_support {

inline std::filesystem::path scratch_dir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("pace_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

// T frames, 7-D actions, state [T,5], proprio [T,4], optional images [T,h,w,3]; phase in
// thirds; values derived from (seed, t, j) so every field differs between episodes.
inline Episode make_episode(int64_t T, int64_t seed, bool success, int64_t image_size = 0, int64_t task_id = 0) {
  Episode e;
  e.info.num_samples = T;
  e.info.task_id = task_id;
  e.info.task_name = "task_" + std::to_string(task_id);
  e.info.instruction = "put the red block in the basket";
  e.info.success = success;
  e.info.source = success ? EpisodeSource::kDemo : EpisodeSource::kRollout;
  e.info.round = 1;
  e.info.seed = seed;
  e.info.init_state = seed % 7;
  e.info.step_limit = 300;
  e.info.num_phases = 3;
  e.actions = NdArray<float>({T, kActionDim});
  for (int64_t t = 0; t < T; ++t)
    for (int64_t j = 0; j < kActionDim; ++j) e.actions.at(t, j) = static_cast<float>(std::sin(0.1 * t + j + seed));
  e.float_obs[kObsState] = NdArray<float>({T, 5});
  e.float_obs[kObsProprio] = NdArray<float>({T, 4});
  for (int64_t t = 0; t < T; ++t) {
    for (int64_t j = 0; j < 5; ++j) e.float_obs[kObsState].at(t, j) = static_cast<float>(t * 0.01 + j + seed);
    for (int64_t j = 0; j < 4; ++j) e.float_obs[kObsProprio].at(t, j) = static_cast<float>(-t * 0.02 + j);
  }
  if (image_size > 0) {
    NdArray<uint8_t> image({T, image_size, image_size, 3});
    for (size_t i = 0; i < image.values.size(); ++i) image.values[i] = static_cast<uint8_t>((i * 31 + seed) % 251);
    e.image_obs[kObsAgentviewRgb] = image;
  }
  e.phase.resize(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) e.phase[static_cast<size_t>(t)] = static_cast<int16_t>(std::min<int64_t>(2, 3 * t / T));
  e.progress.assign(static_cast<size_t>(T), 0.5f);
  e.progress.back() = std::numeric_limits<float>::quiet_NaN();
  e.progress_external.assign(static_cast<size_t>(T), 0.25f);
  return e;
}

}  // namespace pace::testing_support

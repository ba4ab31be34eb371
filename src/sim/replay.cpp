// Replayed camera observations: see replay.h.
#include "sim/replay.h"

#include <cstring>

#include "core/error.h"
#include "sim/tasks/tasks.h"

namespace pace::sim {

std::shared_ptr<const Task> replay_task(const Episode& episode, const std::string& purpose) {
  const EpisodeInfo& info = episode.info;
  if (info.init_state < 0) {
    throw Error("the episode has no init_state, so it cannot be replayed " + purpose, {"", info.name, "init_state"});
  }
  if (episode.actions.rows() <= 0) throw Error("the episode has no frames to replay " + purpose, {"", info.name, ""});
  auto task = make_task(info.task_id);
  if (info.step_limit > 0 && info.step_limit != task->step_limit()) {
    throw Error("step limit " + std::to_string(info.step_limit) + " is not the benchmark task's " +
                    std::to_string(task->step_limit()),
                {"", info.name, "step_limit"});
  }
  return task;
}

const NdArray<float>* recorded_state(const Episode& episode) {
  auto it = episode.float_obs.find(kObsState);
  return it != episode.float_obs.end() && it->second.row_size() == kStateSize ? &it->second : nullptr;
}

std::map<std::string, NdArray<uint8_t>> replay_camera_observations(const Episode& episode, const EnvOptions& cameras) {
  const EpisodeInfo& info = episode.info;
  const ErrorContext where{"", info.name, ""};
  auto task = replay_task(episode, "to render its pictures");
  const int64_t T = episode.actions.rows();
  const NdArray<float>* recorded = recorded_state(episode);
  EnvOptions options = cameras;
  options.state = true;  // the recorded obs/state is checked frame by frame
  Env env(task, info.task_id, options);
  env.reset(info.init_state);
  const int64_t s = options.image_size;
  std::map<std::string, NdArray<uint8_t>> out;
  // Preallocated: a 400-frame episode at 128 x 128 is 20 MB per camera.
  if (options.agentview_rgb) out[kObsAgentviewRgb] = NdArray<uint8_t>({T, s, s, 3});
  if (options.eye_in_hand_rgb) out[kObsEyeInHandRgb] = NdArray<uint8_t>({T, s, s, 3});
  const size_t row = static_cast<size_t>(s * s * 3);
  for (int64_t f = 0; f < T; ++f) {
    const Observation& obs = env.observation();
    if (recorded && std::memcmp(obs.state.data(), recorded->row(f), kStateSize * sizeof(float)) != 0) {
      throw Error("replaying the recorded actions does not reproduce obs/state at frame " + std::to_string(f) +
                      " (not a recording of this simulator)",
                  {"", info.name, kObsState});
    }
    if (options.agentview_rgb) {
      std::memcpy(out[kObsAgentviewRgb].values.data() + static_cast<size_t>(f) * row, obs.agentview_rgb.data(), row);
    }
    if (options.eye_in_hand_rgb) {
      std::memcpy(out[kObsEyeInHandRgb].values.data() + static_cast<size_t>(f) * row, obs.eye_in_hand_rgb.data(), row);
    }
    if (f + 1 == T) break;
    if (env.done()) {
      throw Error("the replay ends at frame " + std::to_string(f) + ", before the recorded " + std::to_string(T), where);
    }
    env.step(episode.actions.row(f), kActionSize);
  }
  return out;
}

}  // namespace pace::sim

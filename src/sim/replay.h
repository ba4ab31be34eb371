#pragma once
// Camera pictures of a recorded episode, rendered again by replaying its actions.
//
// A store recorded without cameras (state and actions only) can still be filmed or given to a
// critic that reads camera features: the Env is deterministic (same task, init_state and
// actions give bitwise the same trajectory), so the pictures rendered on a replay are the
// ones a recording with those cameras would have stored. The loop records its filmed
// evaluations this way and renders only the episodes it films.
//
//   EnvOptions cameras;
//   cameras.agentview_rgb = true;
//   cameras.image_size = 64;
//   auto images = replay_camera_observations(episode, cameras);  // {"agentview_rgb": [T, 64, 64, 3]}
#include <map>
#include <memory>
#include <string>

#include "data/episode.h"
#include "sim/env.h"
#include "sim/task.h"

namespace pace::sim {

// The benchmark task a recorded episode replays in, after the checks every replay needs: an
// init_state, at least one frame, the task's own step limit. `purpose` ends the messages
// ("for a video"). pace::Error naming the episode otherwise.
std::shared_ptr<const Task> replay_task(const Episode& episode, const std::string& purpose);
// The recorded obs/state [T, kStateSize] a replay must reproduce frame by frame; nullptr when
// the episode has none.
const NdArray<float>* recorded_state(const Episode& episode);

// The episode's frames 0..T-1 (before each recorded action) from the cameras `cameras` asks
// for, keyed like a recording's obs/ (kObsAgentviewRgb, kObsEyeInHandRgb). pace::Error, naming
// the episode, when it has no init_state or frames, its step limit is not the task's, a replay
// ends early, or it does not reproduce the recorded obs/state (not from this simulator).
std::map<std::string, NdArray<uint8_t>> replay_camera_observations(const Episode& episode, const EnvOptions& cameras);

}  // namespace pace::sim

#pragma once
// The rollout-video flags that `pace policy eval` and `pace sim collect` share:
// --video DIR, --video-which, --video-size, --critic (the C_hat strip).
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "sim/rollout_video.h"

namespace pace::cli {

struct VideoFlags {
  std::string dir, which = "all", critic;
  int size = 128;
};

void add_video_flags(CLI::App* cmd, VideoFlags& flags);
// Checks the flags (before any rollout runs) and loads the critic; no --video: empty dir.
sim::VideoSettings video_settings(const VideoFlags& flags);
// The written videos as JSON: [{"video", "contact_sheet", "episode", "task_id", "success", "frames"}].
std::string videos_json(const std::vector<sim::RolloutVideo>& videos);

}  // namespace pace::cli

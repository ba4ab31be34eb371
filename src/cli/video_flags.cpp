// Rollout-video flags: see video_flags.h.
#include "cli/video_flags.h"

#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "critic/critic.h"
#include "eval/rollout_videos.h"
#include "sim/env.h"

namespace pace::cli {

void add_video_flags(CLI::App* cmd, VideoFlags& flags) {
  cmd->add_option("--video", flags.dir,
                  "write one MP4 (H.264) per episode to this folder: agentview and eye-in-hand side by side over a "
                  "strip of phase (privileged), outcome so far and, with --critic, C_hat; a contact-sheet PNG beside "
                  "each");
  cmd->add_option("--video-which", flags.which, "all, or outcomes (per task the first success and first failure)")
      ->capture_default_str();
  cmd->add_option("--video-size", flags.size, "each camera's square picture in the video, even, 16..512")
      ->capture_default_str();
  cmd->add_option("--critic", flags.critic, "critic checkpoint (.pt): draw its C_hat under the video's frames");
}

sim::VideoSettings video_settings(const VideoFlags& flags) {
  sim::VideoSettings s;
  if (flags.dir.empty()) {
    if (!flags.critic.empty()) throw Error("--critic draws on videos: it needs --video", {"", "", "--critic"});
    return s;
  }
  s.dir = flags.dir;
  s.which = sim::parse_video_selection(flags.which, "--video-which");
  if (flags.size < 16 || flags.size > sim::kMaxRenderSize || flags.size % 2) {
    throw Error("--video-size must be even in 16.." + std::to_string(sim::kMaxRenderSize), {"", "", "--video-size"});
  }
  s.render.frame_size = flags.size;
  if (!flags.critic.empty()) {
    auto critic = std::make_shared<const Critic>(Critic::load(flags.critic));
    s.curve = eval::critic_cost_curve(critic, flags.critic);
  }
  return s;
}

std::string videos_json(const std::vector<sim::RolloutVideo>& videos) {
  nlohmann::json out = nlohmann::json::array();
  for (const auto& v : videos) {
    out.push_back({{"video", v.video},
                   {"contact_sheet", v.contact_sheet},
                   {"episode", v.episode},
                   {"task_id", v.task_id},
                   {"success", v.success},
                   {"frames", v.frames}});
  }
  return out.dump();
}

}  // namespace pace::cli

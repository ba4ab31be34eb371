// Critic curves for rollout videos: see rollout_videos.h.
#include "eval/rollout_videos.h"

#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "critic/critic.h"

namespace pace::eval {

std::function<sim::VideoCurve(const Episode&)> critic_cost_curve(std::shared_ptr<const Critic> critic,
                                                                 const std::string& critic_file) {
  return [critic, critic_file](const Episode& episode) {
    try {
      critic->check_compatible(episode);
    } catch (const Error& e) {
      throw Error(e.message() + " (critic " + critic_file + ")", e.context());
    }
    sim::VideoCurve curve;
    curve.values = critic->predict(episode).cost_hat;
    const auto& normalizer = critic->cost_model().normalizer();
    if (normalizer.has_task(episode.info.task_id)) curve.top = normalizer.max_cost(episode.info.task_id);
    return curve;
  };
}

std::string videos_text(const std::vector<sim::RolloutVideo>& videos) {
  std::ostringstream out;
  char line[1024];
  for (const auto& v : videos) {
    std::snprintf(line, sizeof line, "%s  task %lld %s  %s  %lld frames %dx%d\n", v.video.c_str(),
                  static_cast<long long>(v.task_id), v.task_name.c_str(), v.success ? "success" : "failure",
                  static_cast<long long>(v.frames), v.width, v.height);
    out << line;
  }
  return out.str();
}

}  // namespace pace::eval

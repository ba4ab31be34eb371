#pragma once
// The pieces of rollout videos (sim/rollout_video.h) that know about a critic: its C_hat
// as the curve under the frames. `pace policy eval --video`, `pace sim collect --video` and
// the loop's last-round videos share them. Torch-free (through the Critic front end).
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "sim/rollout_video.h"

namespace pace {
class Critic;
}

namespace pace::eval {

// C_hat of an episode (return units), the strip's top at the task's largest target (a failure
// at the step limit). An episode the critic cannot read is a pace::Error naming `critic_file`.
std::function<sim::VideoCurve(const Episode&)> critic_cost_curve(std::shared_ptr<const Critic> critic,
                                                                 const std::string& critic_file);

// One line per video: "<path>  task <id> <name>  success|failure  <frames> frames".
std::string videos_text(const std::vector<sim::RolloutVideo>& videos);

}  // namespace pace::eval

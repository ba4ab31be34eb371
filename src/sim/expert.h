#pragma once
// The scripted expert: reads privileged state through World and reaches the current
// phase's subgoal with a small state machine per subgoal kind. Noise makes demonstrations
// vary in quality: action noise, hesitations, placement error, and slips (the gripper opens
// mid-carry), after which the expert notices and grasps again.
#include <cstdint>
#include <vector>

#include "core/rng.h"
#include "sim/task.h"

namespace pace::sim {

struct ExpertSettings {
  double noise = 0.0;                 // 0 = noiseless; each effect below scales with it
  double action_noise_m = 0.004;      // std of the position noise per step, at noise 1
  double hesitation_prob = 0.03;      // chance per step of starting a pause, at noise 1
  int hesitation_max_steps = 12;      // longest pause
  double place_error_m = 0.012;       // std of the placement target offset, at noise 1
  double slip_prob = 0.3;             // chance per carry that the grip opens, at noise 1
};

class Expert {
 public:
  Expert(const Task& task, ExpertSettings settings, uint64_t seed);
  virtual ~Expert() = default;
  // 7-D action (delta position m, delta rotation axis-angle, gripper -1 open .. +1 closed).
  virtual std::vector<float> act(const World& world, int phase);

 protected:
  struct Command {
    Vec3 target;
    double gripper;
    bool safe_route;  // rise to travel height before moving sideways
  };
  Command grasp(const World& w, const Subgoal& g);
  Command place(const World& w, const Subgoal& g);
  Command drawer(const World& w, const Subgoal& g, bool open);
  Command knob(const World& w, const Subgoal& g);
  void enter_phase(int phase);

  const Task& task_;
  std::vector<Subgoal> subgoals_;
  ExpertSettings settings_;
  Rng rng_;
  int phase_ = -1;
  int stage_ = 0;
  int counter_ = 0;
  int hesitation_left_ = 0;
  int slip_at_ = -1;
  int slip_left_ = 0;
  double last_progress_ = 0;
  Vec3 place_offset_{0, 0, 0};
};

}  // namespace pace::sim

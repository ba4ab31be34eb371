#pragma once
// Task "plates_left_right": put the red block on the left plate and the green block on the right plate.
#include "sim/task.h"

namespace pace::sim {

class PlatesLeftRight : public Task {
 public:
  std::string name() const override { return "plates_left_right"; }
  std::string instruction() const override { return "put the red block on the left plate and the green block on the right plate"; }
  int64_t step_limit() const override { return 400; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kRed = 0;
  static constexpr int kGreen = 1;
  static constexpr int kLeft = 2;
  static constexpr int kRight = 3;
};

}  // namespace pace::sim

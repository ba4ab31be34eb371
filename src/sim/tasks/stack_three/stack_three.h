#pragma once
// Task "stack_three": stack the red block on the blue block and the green block on the red block.
#include "sim/task.h"

namespace pace::sim {

class StackThree : public Task {
 public:
  std::string name() const override { return "stack_three"; }
  std::string instruction() const override { return "stack the red block on the blue block and the green block on the red block"; }
  int64_t step_limit() const override { return 450; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kBlue = 0;
  static constexpr int kRed = 1;
  static constexpr int kGreen = 2;
};

}  // namespace pace::sim

#pragma once
// Task "stove_pot": turn on the stove and put the pot on it.
#include "sim/task.h"

namespace pace::sim {

class StovePot : public Task {
 public:
  std::string name() const override { return "stove_pot"; }
  std::string instruction() const override { return "turn on the stove and put the pot on it"; }
  int64_t step_limit() const override { return 400; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kStove = 0;
  static constexpr int kPot = 1;
};

}  // namespace pace::sim

#pragma once
// Task "stove_pot_plate": turn on the stove, put the pot on it and put the red block on the plate.
#include "sim/task.h"

namespace pace::sim {

class StovePotPlate : public Task {
 public:
  std::string name() const override { return "stove_pot_plate"; }
  std::string instruction() const override { return "turn on the stove, put the pot on it and put the red block on the plate"; }
  int64_t step_limit() const override { return 520; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kStove = 0;
  static constexpr int kPot = 1;
  static constexpr int kPlate = 2;
  static constexpr int kRed = 3;
};

}  // namespace pace::sim

#include "sim/tasks/stack_three/stack_three.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void StackThree::build_scene(SceneBuilder& scene) const {
  scene.add_block("blue_block", kColorBlue);
  scene.add_block("red_block", kColorRed);
  scene.add_block("green_block", kColorGreen);
}

void StackThree::set_initial_state(World& world, int64_t init_state) const {
  world.place_movable(kBlue, jittered(name(), init_state, 0, -0.05, 0.0, 0.03, geom::kBlockHalf), 0.0);
  world.place_movable(kRed, jittered(name(), init_state, 1, 0.12, -0.12, 0.03, geom::kBlockHalf), 0.0);
  world.place_movable(kGreen, jittered(name(), init_state, 2, 0.12, 0.12, 0.03, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> StackThree::subgoals() const {
  return {
      {SubgoalKind::kGrasp, kRed, -1, "grasp the red block"},
      {SubgoalKind::kStackOn, kRed, kBlue, "stack the red block on the blue block"},
      {SubgoalKind::kGrasp, kGreen, -1, "grasp the green block"},
      {SubgoalKind::kStackOn, kGreen, kRed, "stack the green block on the red block"},
  };
}

}  // namespace pace::sim

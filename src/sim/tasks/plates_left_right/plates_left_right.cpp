#include "sim/tasks/plates_left_right/plates_left_right.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void PlatesLeftRight::build_scene(SceneBuilder& scene) const {
  scene.add_block("red_block", kColorRed);
  scene.add_block("green_block", kColorGreen);
  scene.add_plate("left_plate");
  scene.add_plate("right_plate");
}

void PlatesLeftRight::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kLeft, jittered(name(), init_state, 0, -0.1, -0.15, 0.02));
  world.place_fixture(kRight, jittered(name(), init_state, 1, -0.1, 0.15, 0.02));
  world.place_movable(kRed, jittered(name(), init_state, 2, 0.15, -0.06, 0.02, geom::kBlockHalf), 0.0);
  world.place_movable(kGreen, jittered(name(), init_state, 3, 0.05, 0.08, 0.02, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> PlatesLeftRight::subgoals() const {
  return {
      {SubgoalKind::kGrasp, kRed, -1, "grasp the red block"},
      {SubgoalKind::kPlaceOnPlate, kRed, kLeft, "put the red block on the left plate"},
      {SubgoalKind::kGrasp, kGreen, -1, "grasp the green block"},
      {SubgoalKind::kPlaceOnPlate, kGreen, kRight, "put the green block on the right plate"},
  };
}

}  // namespace pace::sim

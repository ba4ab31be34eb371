#include "sim/tasks/stove_pot_plate/stove_pot_plate.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void StovePotPlate::build_scene(SceneBuilder& scene) const {
  scene.add_stove("stove");
  scene.add_pot("pot");
  scene.add_plate("plate");
  scene.add_block("red_block", kColorRed);
}

void StovePotPlate::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kStove, jittered(name(), init_state, 0, -0.15, -0.15, 0.02));
  world.place_movable(kPot, jittered(name(), init_state, 1, 0.12, 0.12, 0.02), 0.0);
  world.place_fixture(kPlate, jittered(name(), init_state, 2, -0.12, 0.15, 0.02));
  world.place_movable(kRed, jittered(name(), init_state, 3, 0.15, -0.05, 0.02, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> StovePotPlate::subgoals() const {
  return {
      {SubgoalKind::kTurnOnKnob, -1, kStove, "turn on the stove"},
      {SubgoalKind::kGrasp, kPot, -1, "grasp the pot"},
      {SubgoalKind::kPlaceOnBurner, kPot, kStove, "put the pot on the stove"},
      {SubgoalKind::kGrasp, kRed, -1, "grasp the red block"},
      {SubgoalKind::kPlaceOnPlate, kRed, kPlate, "put the red block on the plate"},
  };
}

}  // namespace pace::sim

#include "sim/tasks/stove_pot/stove_pot.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void StovePot::build_scene(SceneBuilder& scene) const {
  scene.add_stove("stove");
  scene.add_pot("pot");
}

void StovePot::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kStove, jittered(name(), init_state, 0, -0.15, -0.12, 0.02));
  world.place_movable(kPot, jittered(name(), init_state, 1, 0.1, 0.12, 0.03), 0.0);
}

std::vector<Subgoal> StovePot::subgoals() const {
  return {
      {SubgoalKind::kTurnOnKnob, -1, kStove, "turn on the stove"},
      {SubgoalKind::kGrasp, kPot, -1, "grasp the pot"},
      {SubgoalKind::kPlaceOnBurner, kPot, kStove, "put the pot on the stove"},
  };
}

}  // namespace pace::sim

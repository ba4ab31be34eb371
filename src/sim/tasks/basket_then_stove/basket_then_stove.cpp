#include "sim/tasks/basket_then_stove/basket_then_stove.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void BasketThenStove::build_scene(SceneBuilder& scene) const {
  scene.add_block("yellow_block", kColorYellow);
  scene.add_basket("basket");
  scene.add_stove("stove");
}

void BasketThenStove::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kBasket, jittered(name(), init_state, 0, -0.12, 0.15, 0.02));
  world.place_fixture(kStove, jittered(name(), init_state, 1, -0.12, -0.15, 0.02));
  world.place_movable(kYellow, jittered(name(), init_state, 2, 0.15, 0.0, 0.03, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> BasketThenStove::subgoals() const {
  return {
      {SubgoalKind::kGrasp, kYellow, -1, "grasp the yellow block"},
      {SubgoalKind::kPlaceInBasket, kYellow, kBasket, "put the yellow block in the basket"},
      {SubgoalKind::kTurnOnKnob, -1, kStove, "turn on the stove"},
  };
}

}  // namespace pace::sim

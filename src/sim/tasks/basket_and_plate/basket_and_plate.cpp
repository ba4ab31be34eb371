#include "sim/tasks/basket_and_plate/basket_and_plate.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void BasketAndPlate::build_scene(SceneBuilder& scene) const {
  scene.add_block("green_block", kColorGreen);
  scene.add_block("blue_block", kColorBlue);
  scene.add_basket("basket");
  scene.add_plate("plate");
}

void BasketAndPlate::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kBasket, jittered(name(), init_state, 0, -0.12, 0.12, 0.02));
  world.place_fixture(kPlate, jittered(name(), init_state, 1, -0.12, -0.14, 0.02));
  world.place_movable(kGreen, jittered(name(), init_state, 2, 0.15, 0.08, 0.03, geom::kBlockHalf), 0.0);
  world.place_movable(kBlue, jittered(name(), init_state, 3, 0.03, -0.08, 0.03, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> BasketAndPlate::subgoals() const {
  return {
      {SubgoalKind::kGrasp, kGreen, -1, "grasp the green block"},
      {SubgoalKind::kPlaceInBasket, kGreen, kBasket, "put the green block in the basket"},
      {SubgoalKind::kGrasp, kBlue, -1, "grasp the blue block"},
      {SubgoalKind::kPlaceOnPlate, kBlue, kPlate, "put the blue block on the plate"},
  };
}

}  // namespace pace::sim

#include "sim/tasks/basket_red_blue/basket_red_blue.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void BasketRedBlue::build_scene(SceneBuilder& scene) const {
  scene.add_block("red_block", kColorRed);
  scene.add_block("blue_block", kColorBlue);
  scene.add_basket("basket");
}

void BasketRedBlue::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kBasket, jittered(name(), init_state, 0, -0.12, 0.12, 0.03));
  world.place_movable(kRed, jittered(name(), init_state, 1, 0.08, -0.12, 0.04, geom::kBlockHalf), 0.0);
  world.place_movable(kBlue, jittered(name(), init_state, 2, 0.14, 0.1, 0.03, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> BasketRedBlue::subgoals() const {
  return {
      {SubgoalKind::kGrasp, kRed, -1, "grasp the red block"},
      {SubgoalKind::kPlaceInBasket, kRed, kBasket, "put the red block in the basket", {-0.03, 0, 0}},
      {SubgoalKind::kGrasp, kBlue, -1, "grasp the blue block"},
      {SubgoalKind::kPlaceInBasket, kBlue, kBasket, "put the blue block in the basket", {0.03, 0, 0}},
  };
}

}  // namespace pace::sim

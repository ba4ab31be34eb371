#include "sim/tasks/drawer_place_close/drawer_place_close.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void DrawerPlaceClose::build_scene(SceneBuilder& scene) const {
  scene.add_cabinet("cabinet");
  scene.add_block("red_block", kColorRed);
}

void DrawerPlaceClose::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kCabinet, jittered(name(), init_state, 0, -0.2, 0.1, 0.02));
  world.place_movable(kRed, jittered(name(), init_state, 1, 0.12, -0.12, 0.03, geom::kBlockHalf), 0.0);
  world.set_drawer_opening(kCabinet, geom::kTrayOpenMax - 0.01);  // starts open
}

std::vector<Subgoal> DrawerPlaceClose::subgoals() const {
  return {
      {SubgoalKind::kGrasp, kRed, -1, "grasp the red block"},
      {SubgoalKind::kPlaceInDrawer, kRed, kCabinet, "put the red block in the drawer"},
      {SubgoalKind::kCloseDrawer, -1, kCabinet, "close the drawer"},
  };
}

}  // namespace pace::sim

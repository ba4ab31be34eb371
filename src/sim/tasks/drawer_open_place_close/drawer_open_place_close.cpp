#include "sim/tasks/drawer_open_place_close/drawer_open_place_close.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void DrawerOpenPlaceClose::build_scene(SceneBuilder& scene) const {
  scene.add_cabinet("cabinet");
  scene.add_block("blue_block", kColorBlue);
}

void DrawerOpenPlaceClose::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kCabinet, jittered(name(), init_state, 0, -0.18, 0.12, 0.02));
  world.place_movable(kBlue, jittered(name(), init_state, 1, 0.1, -0.12, 0.03, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> DrawerOpenPlaceClose::subgoals() const {
  return {
      {SubgoalKind::kOpenDrawer, -1, kCabinet, "open the drawer"},
      {SubgoalKind::kGrasp, kBlue, -1, "grasp the blue block"},
      {SubgoalKind::kPlaceInDrawer, kBlue, kCabinet, "put the blue block in the drawer"},
      {SubgoalKind::kCloseDrawer, -1, kCabinet, "close the drawer"},
  };
}

}  // namespace pace::sim

#include "sim/tasks/drawer_open_place/drawer_open_place.h"

#include "sim/tasks/layout.h"

namespace pace::sim {

void DrawerOpenPlace::build_scene(SceneBuilder& scene) const {
  scene.add_cabinet("cabinet");
  scene.add_block("yellow_block", kColorYellow);
}

void DrawerOpenPlace::set_initial_state(World& world, int64_t init_state) const {
  world.place_fixture(kCabinet, jittered(name(), init_state, 0, -0.18, 0.12, 0.02));
  world.place_movable(kYellow, jittered(name(), init_state, 1, 0.1, -0.1, 0.04, geom::kBlockHalf), 0.0);
}

std::vector<Subgoal> DrawerOpenPlace::subgoals() const {
  return {
      {SubgoalKind::kOpenDrawer, -1, kCabinet, "open the drawer"},
      {SubgoalKind::kGrasp, kYellow, -1, "grasp the yellow block"},
      {SubgoalKind::kPlaceInDrawer, kYellow, kCabinet, "put the yellow block in the drawer"},
  };
}

}  // namespace pace::sim

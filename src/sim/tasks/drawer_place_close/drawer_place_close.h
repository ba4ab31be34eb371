#pragma once
// Task "drawer_place_close": put the red block in the drawer and close it.
#include "sim/task.h"

namespace pace::sim {

class DrawerPlaceClose : public Task {
 public:
  std::string name() const override { return "drawer_place_close"; }
  std::string instruction() const override { return "put the red block in the drawer and close it"; }
  int64_t step_limit() const override { return 400; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kCabinet = 0;
  static constexpr int kRed = 1;
};

}  // namespace pace::sim

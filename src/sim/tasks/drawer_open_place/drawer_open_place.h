#pragma once
// Task "drawer_open_place": open the drawer and put the yellow block in it.
#include "sim/task.h"

namespace pace::sim {

class DrawerOpenPlace : public Task {
 public:
  std::string name() const override { return "drawer_open_place"; }
  std::string instruction() const override { return "open the drawer and put the yellow block in it"; }
  int64_t step_limit() const override { return 400; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kCabinet = 0;
  static constexpr int kYellow = 1;
};

}  // namespace pace::sim

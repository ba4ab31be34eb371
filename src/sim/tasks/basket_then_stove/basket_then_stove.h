#pragma once
// Task "basket_then_stove": put the yellow block in the basket and turn on the stove.
#include "sim/task.h"

namespace pace::sim {

class BasketThenStove : public Task {
 public:
  std::string name() const override { return "basket_then_stove"; }
  std::string instruction() const override { return "put the yellow block in the basket and turn on the stove"; }
  int64_t step_limit() const override { return 400; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kYellow = 0;
  static constexpr int kBasket = 1;
  static constexpr int kStove = 2;
};

}  // namespace pace::sim

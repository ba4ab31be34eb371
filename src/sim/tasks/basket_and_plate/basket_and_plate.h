#pragma once
// Task "basket_and_plate": put the green block in the basket and the blue block on the plate.
#include "sim/task.h"

namespace pace::sim {

class BasketAndPlate : public Task {
 public:
  std::string name() const override { return "basket_and_plate"; }
  std::string instruction() const override { return "put the green block in the basket and the blue block on the plate"; }
  int64_t step_limit() const override { return 400; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kGreen = 0;
  static constexpr int kBlue = 1;
  static constexpr int kBasket = 2;
  static constexpr int kPlate = 3;
};

}  // namespace pace::sim

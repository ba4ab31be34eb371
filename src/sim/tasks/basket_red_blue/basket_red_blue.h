#pragma once
// Task "basket_red_blue": put both the red block and the blue block in the basket.
#include "sim/task.h"

namespace pace::sim {

class BasketRedBlue : public Task {
 public:
  std::string name() const override { return "basket_red_blue"; }
  std::string instruction() const override { return "put both the red block and the blue block in the basket"; }
  int64_t step_limit() const override { return 400; }
  void build_scene(SceneBuilder& scene) const override;
  void set_initial_state(World& world, int64_t init_state) const override;
  std::vector<Subgoal> subgoals() const override;

 private:
  // Entity indices, in the order build_scene adds them.
  static constexpr int kRed = 0;
  static constexpr int kBlue = 1;
  static constexpr int kBasket = 2;
};

}  // namespace pace::sim

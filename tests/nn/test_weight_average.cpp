// The exponential moving average of weights against the recurrence written out by hand.
#include "nn/weight_average.h"

#include <gtest/gtest.h>

#include <algorithm>

namespace pace::nn {
namespace {

TEST(WeightAverage, FollowsTheRampedRecurrence) {
  torch::Tensor w = torch::zeros({3}, torch::kFloat64);
  WeightAverage average({w}, 0.9);
  double shadow = 0.0;  // every element moves alike
  for (int n = 1; n <= 30; ++n) {
    w.fill_(static_cast<double>(n));
    average.update();
    const double d = std::min(0.9, (1.0 + n) / (10.0 + n));
    shadow = d * shadow + (1.0 - d) * n;
  }
  EXPECT_EQ(w[0].item<double>(), 30.0);  // update() leaves the iterate alone
  average.copy_to_parameters();
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(w[i].item<double>(), shadow, 1e-12);
  EXPECT_LT(shadow, 30.0);
}

TEST(WeightAverage, DecayZeroKeepsTheLastIterate) {
  torch::Tensor w = torch::ones({2, 2});
  WeightAverage average({w}, 0.0);
  EXPECT_FALSE(average.enabled());
  w.fill_(5.0f);
  average.update();
  average.copy_to_parameters();
  EXPECT_EQ(w[1][1].item<float>(), 5.0f);
}

TEST(WeightAverage, AveragesParametersThatRequireGradients) {
  torch::nn::Linear layer(2, 1);
  std::vector<torch::Tensor> params = layer->parameters();
  const torch::Tensor start = params[0].detach().clone();
  WeightAverage average(params, 0.99);
  {
    torch::NoGradGuard no_grad;
    params[0].add_(1.0);
  }
  average.update();  // d = min(0.99, 2/11): shadow = start + 9/11
  average.copy_to_parameters();
  EXPECT_TRUE(torch::allclose(params[0], start + 9.0 / 11.0, 1e-6, 1e-6));
  EXPECT_TRUE(params[0].requires_grad());
}

}  // namespace
}  // namespace pace::nn

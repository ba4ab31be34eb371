#include "targets/cost_normalizer.h"

#include <gtest/gtest.h>

#include "core/error.h"

namespace pace {
namespace {

TEST(CostNormalizer, RoundTripAndClipping) {
  CostNormalizer n({{0, 1040.0}, {3, 200.0}});
  for (double cost : {0.0, 1.0, 333.3, 1040.0}) EXPECT_NEAR(n.denormalize(0, n.normalize(0, cost)), cost, 1e-9);
  EXPECT_DOUBLE_EQ(n.normalize(3, 50.0), 0.25);
  EXPECT_DOUBLE_EQ(n.normalize(3, 500.0), 1.0);
  EXPECT_THROW(n.normalize(7, 1.0), Error);
  CostNormalizer back = CostNormalizer::from_json(n.to_json());
  EXPECT_EQ(back.max_cost_by_task(), n.max_cost_by_task());
  EXPECT_THROW(CostNormalizer({{0, 0.0}}), Error);
}

TEST(CostBins, CentresSpanTheUnitInterval) {
  CostBins bins(201);
  EXPECT_EQ(bins.size(), 201);
  EXPECT_DOUBLE_EQ(bins.centres().front(), 0.0);
  EXPECT_DOUBLE_EQ(bins.centres()[100], 0.5);
  EXPECT_DOUBLE_EQ(bins.centres().back(), 1.0);
  EXPECT_THROW(CostBins(1), Error);
}

TEST(CostBins, TwoHotExpectationEqualsTheValue) {
  CostBins bins(201);
  for (double v : {0.0, 0.001, 0.123456, 0.5, 0.7771, 0.999, 1.0}) {
    auto p = bins.two_hot(v);
    double mass = 0;
    int nonzero = 0;
    for (float x : p) {
      mass += x;
      nonzero += x > 0;
    }
    EXPECT_NEAR(mass, 1.0, 1e-6);
    EXPECT_LE(nonzero, 2);
    EXPECT_NEAR(bins.expectation(p.data()), v, 1e-6) << v;
  }
  // Values outside [0,1] are clipped before the split.
  EXPECT_NEAR(bins.expectation(bins.two_hot(1.7).data()), 1.0, 1e-7);
  EXPECT_NEAR(bins.expectation(bins.two_hot(-0.2).data()), 0.0, 1e-7);
}

TEST(CostBins, NeighbouringBinsShareTheMass) {
  CostBins bins(5);  // centres 0, .25, .5, .75, 1
  auto p = bins.two_hot(0.3);
  EXPECT_NEAR(p[1], 0.8, 1e-6);
  EXPECT_NEAR(p[2], 0.2, 1e-6);
}

}  // namespace
}  // namespace pace

#include "core/rng.h"

#include <gtest/gtest.h>

namespace pace {
namespace {

TEST(Rng, SameSeedSameStream) {
  Rng a(42), b(42);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(a.uniform(), b.uniform());
}

TEST(Rng, DifferentSeedsDiffer) {
  Rng a(1), b(2);
  int equal = 0;
  for (int i = 0; i < 100; ++i) equal += a.uniform() == b.uniform();
  EXPECT_LT(equal, 3);
}

TEST(Rng, SplitStreamsAreIndependentOfConsumptionOrder) {
  Rng parent(7);
  Rng child_before = parent.split(3);
  parent.uniform();
  parent.uniform();
  Rng child_after = parent.split(3);  // depends on the seed only, not on draws
  EXPECT_EQ(child_before.uniform(), child_after.uniform());
  EXPECT_NE(parent.split(3).uniform(), parent.split(4).uniform());
}

TEST(Rng, ShuffleIsAPermutationAndDeterministic) {
  std::vector<int> v(50), w;
  for (int i = 0; i < 50; ++i) v[i] = i;
  w = v;
  Rng a(5), b(5);
  a.shuffle(v);
  b.shuffle(w);
  EXPECT_EQ(v, w);
  std::vector<int> sorted = v;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < 50; ++i) EXPECT_EQ(sorted[i], i);
  int fixed_points = 0;
  for (int i = 0; i < 50; ++i) fixed_points += v[i] == i;
  EXPECT_LT(fixed_points, 10);
}

TEST(Rng, IntegerStaysInClosedRange) {
  Rng r(9);
  bool saw_lo = false, saw_hi = false;
  for (int i = 0; i < 1000; ++i) {
    int64_t x = r.integer(-2, 2);
    ASSERT_GE(x, -2);
    ASSERT_LE(x, 2);
    saw_lo |= x == -2;
    saw_hi |= x == 2;
  }
  EXPECT_TRUE(saw_lo && saw_hi);
}

}  // namespace
}  // namespace pace

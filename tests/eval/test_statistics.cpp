// Exact statistics against values computed independently by
// tests/reference/statistics_reference.py (exact Fractions, full enumeration of all sign
// assignments, math.comb for Fisher), against the paper's own figures, and against a brute-force
// enumeration written here for random inputs.
#include "eval/statistics.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "core/error.h"

namespace pace {
namespace {

std::vector<double> parse(const std::string& text) {
  std::vector<double> values;
  std::stringstream in(text);
  std::string part;
  while (std::getline(in, part, ',')) values.push_back(std::stod(part));
  return values;
}

// The paper (LIBERO-Long): PACE improves over ReCAP on 8 tasks and ties on 2: W = 0, exact
// p = 2/256 = 0.0078.
TEST(Wilcoxon, PaperEightPositiveTwoTies) {
  const auto r = wilcoxon_signed_rank(parse("90,85,70,95,60,80,75,88,100,50"), parse("80,80,60,90,40,75,70,80,100,50"));
  EXPECT_EQ(r.n, 8);
  EXPECT_EQ(r.w, 0.0);
  EXPECT_EQ(r.w_minus, 0.0);
  EXPECT_EQ(r.w_plus, 36.0);
  EXPECT_EQ(r.p, 2.0 / 256.0);
  EXPECT_NEAR(r.p, 0.0078, 5e-5);
}

// Expected values: statistics_reference.py, section "wilcoxon".
TEST(Wilcoxon, MatchesReferenceScript) {
  struct Case {
    const char* a;
    const char* b;
    double w;
    int64_t n;
    double p;
  };
  const Case cases[] = {
      // decimal_ties_mixed: 0.8-0.7 and 0.9-0.8 are one tie group although they differ in binary.
      {"0.8,0.6,0.9,0.5,0.7,0.65,0.3,0.55,0.95,0.4", "0.7,0.65,0.8,0.6,0.7,0.5,0.35,0.45,0.9,0.5", 16.0, 9,
       131.0 / 256.0},
      // n15_ties: three zero differences dropped, several tie groups with half-integer W.
      {"12,7,9,15,3,8,10,6,11,14,5,9,13,4,7", "10,9,9,11,6,5,7,6,14,9,5,4,12,7,2", 20.5, 12, 41.0 / 256.0},
      // n12_one_negative: the largest |d| is the one negative.
      {"5,6,7,8,9,10,11,12,13,14,15,16", "4,4,4,4,4,4,4,4,4,4,4,30", 12.0, 12, 35.0 / 1024.0},
  };
  for (const auto& c : cases) {
    const auto r = wilcoxon_signed_rank(parse(c.a), parse(c.b));
    EXPECT_EQ(r.n, c.n) << c.a;
    EXPECT_DOUBLE_EQ(r.w, c.w) << c.a;
    EXPECT_NEAR(r.p, c.p, 1e-12) << c.a;
  }
}

// Brute force over all 2^n sign assignments with the same midranks, written independently of
// the dynamic programme: the two must agree on random integer data with many ties.
TEST(Wilcoxon, DynamicProgrammeEqualsEnumeration) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> value(0, 6);
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 1 + trial % 14;
    std::vector<double> a(n), b(n);
    for (int i = 0; i < n; ++i) {
      a[i] = value(rng);
      b[i] = value(rng);
    }
    const auto r = wilcoxon_signed_rank(a, b);
    std::vector<double> d;
    for (int i = 0; i < n; ++i)
      if (a[i] != b[i]) d.push_back(a[i] - b[i]);
    ASSERT_EQ(r.n, static_cast<int64_t>(d.size()));
    if (d.empty()) {
      EXPECT_EQ(r.p, 1.0);
      continue;
    }
    const size_t m = d.size();
    std::vector<double> rank(m);
    for (size_t i = 0; i < m; ++i) {
      int less = 0, equal = 0;
      for (size_t j = 0; j < m; ++j) {
        if (std::fabs(d[j]) < std::fabs(d[i])) ++less;
        if (std::fabs(d[j]) == std::fabs(d[i])) ++equal;
      }
      rank[i] = less + (equal + 1) / 2.0;  // midrank
    }
    double wp = 0, wm = 0;
    for (size_t i = 0; i < m; ++i) (d[i] > 0 ? wp : wm) += rank[i];
    const double w = std::min(wp, wm);
    int64_t count = 0;
    for (uint64_t mask = 0; mask < (uint64_t{1} << m); ++mask) {
      double p_sum = 0, m_sum = 0;
      for (size_t i = 0; i < m; ++i) ((mask >> i) & 1 ? p_sum : m_sum) += rank[i];
      if (std::min(p_sum, m_sum) <= w + 1e-12) ++count;
    }
    EXPECT_DOUBLE_EQ(r.w, w);
    EXPECT_DOUBLE_EQ(r.p, static_cast<double>(count) / static_cast<double>(uint64_t{1} << m)) << "trial " << trial;
  }
}

TEST(Wilcoxon, SymmetricInArgumentsAndAllZeroGivesOne) {
  const auto a = parse("3,5,2,8,6,1");
  const auto b = parse("1,6,2,3,3,4");
  EXPECT_DOUBLE_EQ(wilcoxon_signed_rank(a, b).p, wilcoxon_signed_rank(b, a).p);
  const auto same = wilcoxon_signed_rank(a, a);
  EXPECT_EQ(same.n, 0);
  EXPECT_EQ(same.p, 1.0);
}

TEST(Wilcoxon, BadInput) {
  EXPECT_THROW(wilcoxon_signed_rank({1, 2}, {1}), Error);
  EXPECT_THROW(wilcoxon_signed_rank({}, {}), Error);
  EXPECT_THROW(wilcoxon_signed_rank({1, NAN}, {1, 2}), Error);
  EXPECT_THROW(wilcoxon_signed_rank(std::vector<double>(1001, 1.0), std::vector<double>(1001, 0.0)), Error);
}

// The paper (real robot): all nine task-evaluation blocks positive: exact p = 2/512, the minimum
// attainable, and 0.0156 after Holm over the four baselines.
TEST(SignFlip, PaperNinePositiveBlocks) {
  const auto r = sign_flip_test(parse("0.9,0.8,0.85,0.7,0.95,0.6,0.75,0.88,0.92"),
                                parse("0.8,0.7,0.8,0.6,0.9,0.5,0.7,0.8,0.9"));
  EXPECT_EQ(r.n, 9);
  EXPECT_EQ(r.p, 2.0 / 512.0);
  const auto adjusted = holm_adjust({r.p, r.p, r.p, r.p});
  for (double p : adjusted) {
    EXPECT_DOUBLE_EQ(p, 0.015625);
    EXPECT_NEAR(p, 0.0156, 5e-5);
  }
}

// Expected values: statistics_reference.py, section "signflip".
TEST(SignFlip, MatchesReferenceScript) {
  EXPECT_DOUBLE_EQ(sign_flip_test(parse("0.5,0.7,0.2,0.9,0.4,0.6,0.3,0.8,0.55,0.65"),
                                  parse("0.4,0.75,0.1,0.6,0.45,0.5,0.35,0.6,0.5,0.7"))
                       .p,
                   83.0 / 512.0);
  // Zero differences are kept (their flips are ties of the statistic).
  EXPECT_DOUBLE_EQ(sign_flip_test(parse("3,1,4,1,5,9,2,6,5,3,5,8"), parse("3,2,3,1,4,7,2,6,6,1,5,5")).p, 13.0 / 64.0);
}

// Meet-in-the-middle counting against a direct loop over all 2^n sign vectors.
TEST(SignFlip, EqualsDirectEnumeration) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> value(-4, 4);
  for (int trial = 0; trial < 30; ++trial) {
    const int n = 1 + trial % 13;
    std::vector<double> a(n), b(n, 0.0);
    for (int i = 0; i < n; ++i) a[i] = value(rng);
    double observed = 0;
    for (double x : a) observed += x;
    int64_t count = 0;
    for (uint64_t mask = 0; mask < (uint64_t{1} << n); ++mask) {
      double s = 0;
      for (int i = 0; i < n; ++i) s += ((mask >> i) & 1) ? -a[i] : a[i];
      if (std::fabs(s) >= std::fabs(observed)) ++count;
    }
    EXPECT_DOUBLE_EQ(sign_flip_test(a, b).p, static_cast<double>(count) / static_cast<double>(uint64_t{1} << n))
        << "trial " << trial;
  }
}

TEST(SignFlip, BadInput) {
  EXPECT_THROW(sign_flip_test({1, 2, 3}, {1, 2}), Error);
  EXPECT_THROW(sign_flip_test(std::vector<double>(41, 1.0), std::vector<double>(41, 0.0)), Error);
}

// Expected values: statistics_reference.py, section "fisher".
// The sign test against counting all 2^n sign assignments of the untied pairs: the two-sided p
// is the share whose smaller count of one sign is at most the observed smaller count.
TEST(SignTest, EqualsEnumerationWithTiesDropped) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> value(0, 4);
  for (int trial = 0; trial < 60; ++trial) {
    const int n = 1 + trial % 16;
    std::vector<double> a(n), b(n);
    int64_t pos = 0, neg = 0, ties = 0;
    for (int i = 0; i < n; ++i) {
      a[i] = value(rng);
      b[i] = value(rng);
      (a[i] > b[i] ? pos : a[i] < b[i] ? neg : ties) += 1;
    }
    const SignTestResult r = sign_test(a, b);
    EXPECT_EQ(r.positive, pos);
    EXPECT_EQ(r.negative, neg);
    EXPECT_EQ(r.ties, ties);
    const int64_t m = pos + neg, k = std::min(pos, neg);
    int64_t extreme = 0;
    for (uint64_t mask = 0; mask < (uint64_t{1} << m); ++mask) {
      const int64_t ones = __builtin_popcountll(mask);
      if (std::min(ones, m - ones) <= k) ++extreme;
    }
    EXPECT_NEAR(r.p, std::ldexp(static_cast<double>(extreme), -static_cast<int>(m)), 1e-12) << "trial " << trial;
  }
}

TEST(SignTest, KnownValuesAndBadInput) {
  // 8 of 8 positive, 2 ties dropped: p = 2 / 256.
  const auto r = sign_test(parse("3,4,5,6,7,8,9,10,1,1"), parse("1,1,1,1,1,1,1,1,1,1"));
  EXPECT_EQ(r.ties, 2);
  EXPECT_EQ(r.p, 2.0 / 256.0);
  EXPECT_EQ(sign_test(parse("1,2"), parse("1,2")).p, 1.0);  // every pair tied
  EXPECT_THROW(sign_test(parse("1,2"), parse("1")), Error);
}

// The counting sign-flip test against direct enumeration of every sign vector, and against
// the meet-in-the-middle test of real values on the same integers.
TEST(SignFlipCounts, EqualsEnumerationAndTheRealValuedTest) {
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> value(0, 30);
  for (int trial = 0; trial < 50; ++trial) {
    const int n = 1 + trial % 15;
    std::vector<int64_t> a(n), b(n);
    std::vector<double> ad(n), bd(n);
    for (int i = 0; i < n; ++i) {
      a[i] = value(rng);
      b[i] = value(rng);
      ad[i] = static_cast<double>(a[i]);
      bd[i] = static_cast<double>(b[i]);
    }
    const SignFlipResult r = sign_flip_test_counts(a, b);
    int64_t observed = 0;
    for (int i = 0; i < n; ++i) observed += a[i] - b[i];
    int64_t extreme = 0;
    for (uint64_t mask = 0; mask < (uint64_t{1} << n); ++mask) {
      int64_t sum = 0;
      for (int i = 0; i < n; ++i) sum += ((mask >> i) & 1 ? -1 : 1) * (a[i] - b[i]);
      if (std::llabs(sum) >= std::llabs(observed)) ++extreme;
    }
    EXPECT_EQ(r.p, std::ldexp(static_cast<double>(extreme), -n)) << "trial " << trial;
    EXPECT_DOUBLE_EQ(r.statistic, static_cast<double>(observed) / n);
    EXPECT_NEAR(r.p, sign_flip_test(ad, bd).p, 1e-12) << "trial " << trial;
  }
}

TEST(SignFlipCounts, ManyBlocksAndBadInput) {
  // 100 blocks all +1: only the two all-equal sign vectors reach |sum| = 100.
  const std::vector<int64_t> ones(100, 1), zeros(100, 0);
  EXPECT_DOUBLE_EQ(sign_flip_test_counts(ones, zeros).p, std::ldexp(2.0, -100));
  EXPECT_THROW(sign_flip_test_counts({1, 2}, {1}), Error);
  EXPECT_THROW(sign_flip_test_counts({}, {}), Error);
}

TEST(Fisher, MatchesReferenceScript) {
  struct Case {
    int64_t a, b, c, d;
    double p, odds;
  };
  const Case cases[] = {
      {3, 1, 1, 3, 0.48571428571428571, 9.0},  // Fisher's tea tasting; R gives 0.4857
      {140, 10, 110, 40, 4.0637251377098837e-06, 5.0909090909090908},
      {120, 30, 95, 55, 0.0020065875830115256, 2.3157894736842106},
      {2, 3, 3, 2, 1.0, 0.44444444444444442},  // symmetric margins: tied probabilities all counted
  };
  for (const auto& c : cases) {
    const auto r = fisher_exact(c.a, c.b, c.c, c.d);
    EXPECT_NEAR(r.p, c.p, 1e-9 * c.p) << c.a << "," << c.b << "," << c.c << "," << c.d;
    EXPECT_DOUBLE_EQ(r.odds_ratio, c.odds);
  }
  const auto zero_cell = fisher_exact(10, 0, 3, 7);
  EXPECT_NEAR(zero_cell.p, 0.0030959752321981426, 1e-14);
  EXPECT_TRUE(std::isinf(zero_cell.odds_ratio));
  EXPECT_TRUE(std::isnan(fisher_exact(0, 0, 3, 7).odds_ratio));
}

TEST(Fisher, SymmetriesAndDegenerateMargins) {
  // Swapping the methods (rows) or the outcomes (columns) leaves the two-sided p unchanged.
  const double p = fisher_exact(12, 5, 4, 11).p;
  EXPECT_NEAR(fisher_exact(4, 11, 12, 5).p, p, 1e-12);
  EXPECT_NEAR(fisher_exact(5, 12, 11, 4).p, p, 1e-12);
  EXPECT_EQ(fisher_exact(0, 0, 0, 0).p, 1.0);
  EXPECT_EQ(fisher_exact(5, 0, 7, 0).p, 1.0);  // one column empty: a single table
  EXPECT_THROW(fisher_exact(-1, 2, 3, 4), Error);
  EXPECT_THROW(fisher_exact(int64_t{1} << 40, 2, 3, 4), Error);
}

// Expected values: statistics_reference.py, section "holm".
TEST(Holm, MatchesReferenceScript) {
  const auto mixed = holm_adjust({0.01, 0.04, 0.03, 0.005});
  const std::vector<double> mixed_expected = {0.03, 0.06, 0.06, 0.02};
  for (size_t i = 0; i < mixed.size(); ++i) EXPECT_NEAR(mixed[i], mixed_expected[i], 1e-15);
  const auto capped = holm_adjust({0.5, 1, 0.2, 0.001, 0.3});
  const std::vector<double> capped_expected = {1, 1, 0.8, 0.005, 0.9};
  for (size_t i = 0; i < capped.size(); ++i) EXPECT_NEAR(capped[i], capped_expected[i], 1e-15);
  EXPECT_TRUE(holm_adjust({}).empty());
}

TEST(Holm, BadInput) {
  EXPECT_THROW(holm_adjust({0.1, 1.5}), Error);
  EXPECT_THROW(holm_adjust({-0.1}), Error);
  EXPECT_THROW(holm_adjust({NAN}), Error);
}

}  // namespace
}  // namespace pace

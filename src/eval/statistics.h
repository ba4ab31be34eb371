#pragma once
// Exact paired statistics of the paper's evaluation (section "Experimental Setup" and the
// real-robot study): Wilcoxon signed-rank over task-wise success rates, the sign-flip test over
// task-evaluation blocks, Fisher's exact test on pooled trials, and Holm's correction.
// Every p-value is exact (no normal approximation): the null distribution is enumerated or
// computed exactly. Bad input is a pace::Error naming the argument.
#include <cstdint>
#include <vector>

namespace pace {

struct WilcoxonResult {
  double w = 0.0;        // min(W+, W-) over the nonzero differences, in midrank units
  double w_plus = 0.0;   // sum of ranks of positive differences a - b
  double w_minus = 0.0;  // sum of ranks of negative differences
  int64_t n = 0;         // nonzero differences used
  double p = 1.0;        // exact two-sided p
};

// Paired two-sided Wilcoxon signed-rank test of a against b (d_i = a_i - b_i):
//   - zero differences are dropped (Wilcoxon's convention): |d| <= eps;
//   - |d| are ranked 1..n with midranks for ties; values within eps of their sorted neighbour
//     are one tie group, so that 0.3 - 0.2 and 0.2 - 0.1 tie as written in decimal;
//   - p = P(min(W+, W-) <= W_obs) over all 2^n equally likely sign assignments, computed by
//     dynamic programming over doubled rank sums (midranks times 2 are integers), which counts
//     exactly the assignments enumeration would; p = 1 when n = 0.
// eps = 1e-9 * max(1, max |a_i|, max |b_i|).
// Different lengths or an empty or non-finite input: pace::Error.
WilcoxonResult wilcoxon_signed_rank(const std::vector<double>& a, const std::vector<double>& b);

struct SignFlipResult {
  double statistic = 0.0;  // observed mean difference mean(a - b)
  int64_t n = 0;           // blocks
  double p = 1.0;          // exact two-sided p
};

// Exact two-sided sign-flip (paired permutation) test over blocks: the statistic is the mean
// difference; p = #{sign vectors e in {-1,+1}^n : |mean(e * d)| >= |mean(d)| - tol} / 2^n with
// tol = 1e-9 * sum |d_i|. All 2^n sign vectors are counted (meet in the middle: the sums of
// the two halves are enumerated and paired by binary search), n <= 40.
SignFlipResult sign_flip_test(const std::vector<double>& a, const std::vector<double>& b);

struct SignTestResult {
  int64_t positive = 0;  // pairs with a > b
  int64_t negative = 0;  // pairs with a < b
  int64_t ties = 0;      // pairs with |a - b| <= eps, dropped
  double p = 1.0;        // exact two-sided p
};

// Exact two-sided sign test of a against b: ties (|a_i - b_i| <= eps, eps as Wilcoxon's) are
// dropped; with n = positive + negative and X ~ Binomial(n, 1/2),
// p = min(1, 2 P(X <= min(positive, negative))); p = 1 when n = 0. Bad input as Wilcoxon's;
// more than 1000 untied pairs: pace::Error.
SignTestResult sign_test(const std::vector<double>& a, const std::vector<double>& b);

// The exact sign-flip test above for integer values (success counts of equal trials), for
// any number of blocks up to 1000: with d_i = a_i - b_i, the null distribution of
// sum(e_i d_i) over all 2^n sign vectors is counted by dynamic programming over the integer
// sums (what enumeration would count, without its 2^n cost);
// p = P(|sum(e d)| >= |sum(d)|); statistic = mean(d). Different lengths, no blocks, more than
// 1000 blocks or sum |d_i| above 10^7: pace::Error.
SignFlipResult sign_flip_test_counts(const std::vector<int64_t>& a, const std::vector<int64_t>& b);

struct FisherResult {
  double p = 1.0;           // exact two-sided p
  double odds_ratio = 0.0;  // sample odds ratio (a d) / (b c); +inf when b c = 0 < a d, NaN when both are 0
};

// Two-sided Fisher exact test on the 2x2 table [[a, b], [c, d]] (first method's successes and
// failures, then the second's): with margins fixed, X = top-left cell is hypergeometric;
// p = sum of P(X = x) over the tables with P(X = x) <= P(X = a) * (1 + 1e-7), R's relative
// tolerance for ties of probability. Negative counts: pace::Error.
FisherResult fisher_exact(int64_t a, int64_t b, int64_t c, int64_t d);

// Holm's step-down correction: with p sorted ascending p_(1) <= .. <= p_(m),
// adj_(i) = max_{j <= i} min(1, (m - j + 1) p_(j)), returned in the input order.
// A p outside [0, 1] or NaN: pace::Error.
std::vector<double> holm_adjust(const std::vector<double>& p);

}  // namespace pace

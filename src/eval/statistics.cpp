#include "eval/statistics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <string>

#include "core/error.h"

namespace pace {

namespace {

void check_paired(const std::vector<double>& a, const std::vector<double>& b, const char* test) {
  if (a.size() != b.size()) {
    throw Error(std::string(test) + ": --a has " + std::to_string(a.size()) + " values but --b has " +
                    std::to_string(b.size()),
                {"", "", "--b"});
  }
  if (a.empty()) throw Error(std::string(test) + ": no pairs given", {"", "", "--a"});
  for (size_t i = 0; i < a.size(); ++i) {
    if (!std::isfinite(a[i])) throw Error("value " + std::to_string(i + 1) + " is not finite", {"", "", "--a"});
    if (!std::isfinite(b[i])) throw Error("value " + std::to_string(i + 1) + " is not finite", {"", "", "--b"});
  }
}

double log_choose(int64_t n, int64_t k) {
  return std::lgamma(static_cast<double>(n) + 1.0) - std::lgamma(static_cast<double>(k) + 1.0) -
         std::lgamma(static_cast<double>(n - k) + 1.0);
}

}  // namespace

WilcoxonResult wilcoxon_signed_rank(const std::vector<double>& a, const std::vector<double>& b) {
  check_paired(a, b, "wilcoxon");
  double scale = 1.0;
  for (size_t i = 0; i < a.size(); ++i) scale = std::max({scale, std::fabs(a[i]), std::fabs(b[i])});
  const double eps = 1e-9 * scale;

  std::vector<double> diff;
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = a[i] - b[i];
    if (std::fabs(d) > eps) diff.push_back(d);  // Wilcoxon's convention: zero differences dropped
  }
  WilcoxonResult result;
  result.n = static_cast<int64_t>(diff.size());
  if (diff.empty()) return result;  // nothing to rank: W = 0, p = 1

  const size_t n = diff.size();
  // The distribution has n (n + 1) + 1 doubled-sum cells and 2^-n underflows past n = 1074.
  if (n > 1000) {
    throw Error("exact Wilcoxon distribution supports at most 1000 nonzero differences, got " + std::to_string(n),
                {"", "", "--a"});
  }
  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t x, size_t y) { return std::fabs(diff[x]) < std::fabs(diff[y]); });
  // Doubled midranks: a tie group holding ranks first..last gets (first + last) / 2 each, so
  // twice that, first + last, is an integer.
  std::vector<int64_t> rank2(n);
  for (size_t start = 0; start < n;) {
    size_t end = start + 1;
    while (end < n && std::fabs(diff[order[end]]) - std::fabs(diff[order[end - 1]]) <= eps) ++end;
    const int64_t doubled = static_cast<int64_t>(start + 1) + static_cast<int64_t>(end);
    for (size_t k = start; k < end; ++k) rank2[order[k]] = doubled;
    start = end;
  }
  int64_t w_plus2 = 0, total2 = 0;
  for (size_t i = 0; i < n; ++i) {
    total2 += rank2[i];
    if (diff[i] > 0) w_plus2 += rank2[i];
  }
  const int64_t w_minus2 = total2 - w_plus2;
  const int64_t w2 = std::min(w_plus2, w_minus2);
  result.w_plus = static_cast<double>(w_plus2) / 2.0;
  result.w_minus = static_cast<double>(w_minus2) / 2.0;
  result.w = static_cast<double>(w2) / 2.0;

  // Null distribution of doubled W+: each rank is positive with probability 1/2 independently.
  // prob[s] = P(doubled W+ = s); every value is k / 2^n, exact in double for n <= 53.
  std::vector<double> prob(static_cast<size_t>(total2) + 1, 0.0);
  prob[0] = 1.0;
  int64_t reach = 0;
  for (size_t i = 0; i < n; ++i) {
    const int64_t r = rank2[i];
    reach += r;
    for (int64_t s = reach; s >= 0; --s) {
      const double keep = prob[static_cast<size_t>(s)];
      const double add = s >= r ? prob[static_cast<size_t>(s - r)] : 0.0;
      prob[static_cast<size_t>(s)] = 0.5 * (keep + add);
    }
  }
  // Two-sided: the assignments whose min(W+, W-) is at most the observed W.
  double p = 0.0;
  for (int64_t s = 0; s <= total2; ++s) {
    if (std::min(s, total2 - s) <= w2) p += prob[static_cast<size_t>(s)];
  }
  result.p = std::min(1.0, p);
  return result;
}

SignFlipResult sign_flip_test(const std::vector<double>& a, const std::vector<double>& b) {
  check_paired(a, b, "signflip");
  const size_t n = a.size();
  if (n > 40) {
    throw Error("exact sign-flip enumeration supports at most 40 blocks, got " + std::to_string(n), {"", "", "--a"});
  }
  std::vector<double> d(n);
  double observed = 0.0, magnitude = 0.0;
  for (size_t i = 0; i < n; ++i) {
    d[i] = a[i] - b[i];
    observed += d[i];
    magnitude += std::fabs(d[i]);
  }
  SignFlipResult result;
  result.n = static_cast<int64_t>(n);
  result.statistic = observed / static_cast<double>(n);
  // The mean and the sum order sign vectors identically, so sums are compared.
  const double threshold = std::fabs(observed) - 1e-9 * magnitude;
  if (threshold <= 0.0) {
    result.p = 1.0;  // every sign vector reaches |sum| >= 0
    return result;
  }
  // Sums of all sign vectors of each half; a vector's sum is built from its lowest bit's
  // predecessor, a path of at most popcount additions.
  auto half_sums = [&d](size_t begin, size_t end) {
    const size_t m = end - begin;
    std::vector<double> sums(size_t{1} << m);
    double base = 0.0;
    for (size_t i = begin; i < end; ++i) base += d[i];
    sums[0] = base;
    for (size_t mask = 1; mask < sums.size(); ++mask) {
      const size_t low = static_cast<size_t>(__builtin_ctzll(mask));
      sums[mask] = sums[mask & (mask - 1)] - 2.0 * d[begin + low];
    }
    return sums;
  };
  const size_t split = n / 2;
  const std::vector<double> left = half_sums(0, split);
  std::vector<double> right = half_sums(split, n);
  std::sort(right.begin(), right.end());
  // Count pairs with x + y >= threshold or x + y <= -threshold (disjoint since threshold > 0).
  uint64_t extreme = 0;
  for (double x : left) {
    extreme += static_cast<uint64_t>(right.end() - std::lower_bound(right.begin(), right.end(), threshold - x));
    extreme += static_cast<uint64_t>(std::upper_bound(right.begin(), right.end(), -threshold - x) - right.begin());
  }
  result.p = std::min(1.0, std::ldexp(static_cast<double>(extreme), -static_cast<int>(n)));
  return result;
}

SignTestResult sign_test(const std::vector<double>& a, const std::vector<double>& b) {
  check_paired(a, b, "sign test");
  double scale = 1.0;
  for (size_t i = 0; i < a.size(); ++i) scale = std::max({scale, std::fabs(a[i]), std::fabs(b[i])});
  const double eps = 1e-9 * scale;  // as wilcoxon_signed_rank's zero differences
  SignTestResult r;
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = a[i] - b[i];
    if (std::fabs(d) <= eps) {
      ++r.ties;
    } else if (d > 0) {
      ++r.positive;
    } else {
      ++r.negative;
    }
  }
  const int64_t n = r.positive + r.negative, k = std::min(r.positive, r.negative);
  if (n == 0) return r;  // every pair tied: p = 1
  if (n > 1000) throw Error("exact sign test supports at most 1000 untied pairs, got " + std::to_string(n), {"", "", "--a"});
  // P(X <= k) for X ~ Binomial(n, 1/2): P(X = 0) = 2^-n, P(X = x + 1) = P(X = x) (n - x) / (x + 1),
  // exact in double while C(n, x) < 2^53 (every term is C(n, x) / 2^n).
  double term = std::ldexp(1.0, -static_cast<int>(n)), tail = 0.0;
  for (int64_t x = 0; x <= k; ++x) {
    tail += term;
    term = term * static_cast<double>(n - x) / static_cast<double>(x + 1);
  }
  r.p = std::min(1.0, 2.0 * tail);
  return r;
}

SignFlipResult sign_flip_test_counts(const std::vector<int64_t>& a, const std::vector<int64_t>& b) {
  if (a.size() != b.size()) {
    throw Error("signflip: --a has " + std::to_string(a.size()) + " values but --b has " + std::to_string(b.size()),
                {"", "", "--b"});
  }
  if (a.empty()) throw Error("signflip: no pairs given", {"", "", "--a"});
  const size_t n = a.size();
  if (n > 1000) throw Error("exact sign-flip counting supports at most 1000 blocks, got " + std::to_string(n), {"", "", "--a"});
  std::vector<int64_t> d(n);
  int64_t observed = 0, total = 0;
  for (size_t i = 0; i < n; ++i) {
    d[i] = a[i] - b[i];
    observed += d[i];
    total += d[i] < 0 ? -d[i] : d[i];
    if (total > 10000000) throw Error("exact sign-flip counting supports sum |a - b| up to 10^7", {"", "", "--a"});
  }
  SignFlipResult result;
  result.n = static_cast<int64_t>(n);
  result.statistic = static_cast<double>(observed) / static_cast<double>(n);
  // prob[t + total] = P(sum of the first i signed |d| = t); each sign +-1 with probability 1/2.
  // Every value is k / 2^i, exact in double for n <= 53.
  const size_t width = static_cast<size_t>(2 * total + 1);
  std::vector<double> prob(width, 0.0), next(width, 0.0);
  prob[static_cast<size_t>(total)] = 1.0;
  for (size_t i = 0; i < n; ++i) {
    const int64_t step = d[i] < 0 ? -d[i] : d[i];
    std::fill(next.begin(), next.end(), 0.0);
    for (int64_t t = 0; t < static_cast<int64_t>(width); ++t) {
      const double here = prob[static_cast<size_t>(t)];
      if (here == 0.0) continue;
      next[static_cast<size_t>(t + step)] += 0.5 * here;  // within the width: |partial sums| <= total
      next[static_cast<size_t>(t - step)] += 0.5 * here;
    }
    prob.swap(next);
  }
  const int64_t threshold = observed < 0 ? -observed : observed;
  double p = 0.0;
  for (int64_t t = -total; t <= total; ++t) {
    if ((t < 0 ? -t : t) >= threshold) p += prob[static_cast<size_t>(t + total)];
  }
  result.p = std::min(1.0, p);
  return result;
}

FisherResult fisher_exact(int64_t a, int64_t b, int64_t c, int64_t d) {
  const char* names[4] = {"A", "B", "C", "D"};
  const int64_t cells[4] = {a, b, c, d};
  for (int i = 0; i < 4; ++i) {
    if (cells[i] < 0) {
      throw Error(std::string("count ") + names[i] + " must be non-negative, got " + std::to_string(cells[i]),
                  {"", "", "--table"});
    }
  }
  FisherResult result;
  // Sample odds ratio (a d) / (b c).
  const double ad = static_cast<double>(a) * static_cast<double>(d);
  const double bc = static_cast<double>(b) * static_cast<double>(c);
  if (bc > 0.0) {
    result.odds_ratio = ad / bc;
  } else {
    result.odds_ratio = ad > 0.0 ? std::numeric_limits<double>::infinity() : std::numeric_limits<double>::quiet_NaN();
  }
  // Every table with these margins is visited; beyond 1e8 trials that is no longer quick (and
  // the cell sums could overflow for absurd counts).
  constexpr int64_t kMaxTotal = 100000000;
  if (a > kMaxTotal || b > kMaxTotal || c > kMaxTotal || d > kMaxTotal || a + b + c + d > kMaxTotal) {
    throw Error("table total exceeds " + std::to_string(kMaxTotal) + " trials", {"", "", "--table"});
  }
  const int64_t row1 = a + b, row2 = c + d, col1 = a + c;
  const int64_t lo = std::max<int64_t>(0, col1 - row2), hi = std::min(row1, col1);
  if (hi == lo) {
    result.p = 1.0;  // margins admit one table only
    return result;
  }
  // Hypergeometric P(X = x) = C(row1, x) C(row2, col1 - x) / C(a + b + c + d, col1); the common
  // denominator cancels in the ratio below, and probabilities are scaled by their maximum (at
  // the mode) so that the comparison with the observed table is relative.
  auto log_weight = [&](int64_t x) { return log_choose(row1, x) + log_choose(row2, col1 - x); };
  double peak = -std::numeric_limits<double>::infinity();
  for (int64_t x = lo; x <= hi; ++x) peak = std::max(peak, log_weight(x));
  const double observed = std::exp(log_weight(a) - peak);
  double all = 0.0, tail = 0.0;
  for (int64_t x = lo; x <= hi; ++x) {
    const double prob = std::exp(log_weight(x) - peak);
    all += prob;
    if (prob <= observed * (1.0 + 1e-7)) tail += prob;  // R's fisher.test relErr
  }
  result.p = std::min(1.0, tail / all);
  return result;
}

std::vector<double> holm_adjust(const std::vector<double>& p) {
  for (size_t i = 0; i < p.size(); ++i) {
    if (!(p[i] >= 0.0 && p[i] <= 1.0)) {
      throw Error("p-value " + std::to_string(i + 1) + " must be in [0, 1], got " + std::to_string(p[i]),
                  {"", "", "--p"});
    }
  }
  const size_t m = p.size();
  std::vector<size_t> order(m);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t x, size_t y) { return p[x] < p[y]; });
  std::vector<double> adjusted(m);
  double running = 0.0;  // step-down: adjusted p never decreases along the sorted order
  for (size_t j = 0; j < m; ++j) {
    const double scaled = std::min(1.0, static_cast<double>(m - j) * p[order[j]]);
    running = std::max(running, scaled);
    adjusted[order[j]] = running;
  }
  return adjusted;
}

}  // namespace pace

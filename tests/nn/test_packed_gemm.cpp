// nn::PackedWeight's products against a double-precision sum and against nn::sgemm (OpenBLAS)
// on the same operands: every tail of its blocks (rows 1 to 13 against blocks of 6, outputs 1
// to 70 against panels of 16), a column block of a wider weight (the sampler's action columns),
// strided rows, alpha, and beta 0 (y's old contents, NaN here, ignored) and 1 (added to).
//
// Tolerance: |got - exact| <= 1e-6 (|x| |w| summed over k + |y|) per element, the rounding
// of a float sum of that many terms (k <= 70 products here, each rounded at most twice); a
// wrong panel, a missing tail column, a dropped k or a transposed weight is off by O(1) of that
// scale. Against nn::sgemm the same bound holds for both, so they agree within twice it.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "core/error.h"
#include "nn/mlp_kernel.h"
#include "nn/packed_gemm.h"

namespace pace::nn {
namespace {

struct Case {
  int64_t rows, out, in, ld_weight, ldx, ldy;
};

TEST(PackedWeight, ProductsMatchADoubleSumAndOpenBlasOverEveryTail) {
  std::mt19937 rng(7);
  std::normal_distribution<float> normal;
  const std::vector<Case> cases = {{1, 1, 1, 1, 1, 1},      {5, 16, 16, 16, 16, 16}, {6, 17, 9, 9, 9, 17},
                                   {7, 70, 64, 182, 70, 75}, {13, 33, 70, 70, 80, 33}, {16, 256, 70, 182, 70, 256},
                                   {12, 15, 3, 5, 3, 15}};
  for (const Case& c : cases) {
    for (const float beta : {0.0f, 1.0f}) {
      SCOPED_TRACE("rows " + std::to_string(c.rows) + " out " + std::to_string(c.out) + " in " +
                   std::to_string(c.in) + " beta " + std::to_string(beta));
      std::vector<float> weight(static_cast<size_t>(c.out * c.ld_weight)), x(static_cast<size_t>(c.rows * c.ldx));
      for (auto& v : weight) v = normal(rng);
      for (auto& v : x) v = normal(rng);
      std::vector<float> y0(static_cast<size_t>(c.rows * c.ldy));
      for (auto& v : y0) v = normal(rng);
      const float alpha = 0.37f;
      PackedWeight packed;
      packed.pack(weight.data(), c.out, c.in, c.ld_weight);
      EXPECT_EQ(packed.out(), c.out);
      EXPECT_EQ(packed.in(), c.in);
      std::vector<float> got = y0, blas = y0;
      if (beta == 0.0f)
        for (int64_t r = 0; r < c.rows; ++r)
          for (int64_t o = 0; o < c.out; ++o) got[static_cast<size_t>(r * c.ldy + o)] = std::numeric_limits<float>::quiet_NaN();
      packed.multiply(x.data(), c.rows, c.ldx, alpha, beta, got.data(), c.ldy);
      sgemm(false, true, c.rows, c.out, c.in, alpha, x.data(), c.ldx, weight.data(), c.ld_weight, beta, blas.data(),
            c.ldy);
      for (int64_t r = 0; r < c.rows; ++r) {
        for (int64_t o = 0; o < c.ldy; ++o) {
          const size_t i = static_cast<size_t>(r * c.ldy + o);
          if (o >= c.out) {  // past the outputs: untouched
            EXPECT_EQ(got[i], y0[i]);
            continue;
          }
          double exact = 0.0, scale = 0.0;
          for (int64_t k = 0; k < c.in; ++k) {
            const double p = static_cast<double>(x[static_cast<size_t>(r * c.ldx + k)]) *
                             weight[static_cast<size_t>(o * c.ld_weight + k)];
            exact += p;
            scale += std::fabs(p);
          }
          exact = alpha * exact + beta * y0[i];
          const double bound = 1e-6 * (alpha * scale + std::fabs(y0[i]));
          EXPECT_LE(std::fabs(got[i] - exact), bound) << "row " << r << " output " << o;
          EXPECT_LE(std::fabs(got[i] - blas[i]), 2.0 * bound) << "row " << r << " output " << o;
        }
      }
    }
  }
}

TEST(PackedWeight, RepackingReusesTheObjectAndTheSameInputsGiveTheSameBits) {
  std::vector<float> a(40 * 24), b(9 * 5), x(11 * 24);
  for (size_t i = 0; i < a.size(); ++i) a[i] = std::sin(0.1f * static_cast<float>(i));
  for (size_t i = 0; i < b.size(); ++i) b[i] = std::cos(0.3f * static_cast<float>(i));
  for (size_t i = 0; i < x.size(); ++i) x[i] = std::cos(0.7f * static_cast<float>(i));
  PackedWeight packed;
  packed.pack(a.data(), 40, 24, 24);
  std::vector<float> first(11 * 40), second(11 * 40);
  packed.multiply(x.data(), 11, 24, 1.0f, 0.0f, first.data(), 40);
  // A smaller weight into the same object, then the first again: the same bits as before.
  packed.pack(b.data(), 9, 5, 5);
  std::vector<float> small(11 * 9), small_ref(11 * 9);
  packed.multiply(x.data(), 11, 24, 1.0f, 0.0f, small.data(), 9);
  sgemm(false, true, 11, 9, 5, 1.0f, x.data(), 24, b.data(), 5, 0.0f, small_ref.data(), 9);
  for (size_t i = 0; i < small.size(); ++i) EXPECT_NEAR(small[i], small_ref[i], 1e-5);
  packed.pack(a.data(), 40, 24, 24);
  packed.multiply(x.data(), 11, 24, 1.0f, 0.0f, second.data(), 40);
  EXPECT_EQ(first, second);
}

TEST(PackedWeight, RejectsEmptyShapesAndOtherBetas) {
  PackedWeight packed;
  std::vector<float> w(6, 1.0f), x(3, 1.0f), y(2, 0.0f);
  EXPECT_THROW(packed.pack(w.data(), 0, 3, 3), Error);
  EXPECT_THROW(packed.pack(w.data(), 2, 3, 2), Error);
  packed.pack(w.data(), 2, 3, 3);
  EXPECT_THROW(packed.multiply(x.data(), 1, 3, 1.0f, 0.5f, y.data(), 2), Error);
  packed.multiply(x.data(), 1, 3, 1.0f, 0.0f, y.data(), 2);
  EXPECT_EQ(y, (std::vector<float>{3.0f, 3.0f}));
}

}  // namespace
}  // namespace pace::nn

// nn::gather_rows against LibTorch's index_select and its autograd: the rows, and the table's
// gradient for repeated, missing and out-of-order indices, within 1e-6 of its scale (the same
// sums in another order; each table row sums at most a few dozen gradient rows here).
#include "nn/gather_rows.h"

#include <gtest/gtest.h>

#include "core/error.h"

namespace pace::nn {
namespace {

TEST(GatherRows, RowsAndTableGradientMatchIndexSelect) {
  torch::manual_seed(5);
  struct Case {
    int64_t rows, cols, n;
  };
  for (const Case c : {Case{3, 16, 427}, Case{1025, 16, 4096}, Case{256, 64, 1}, Case{7, 5, 40}}) {
    const std::string what = std::to_string(c.rows) + " x " + std::to_string(c.cols) + ", " + std::to_string(c.n);
    torch::Tensor table = torch::randn({c.rows, c.cols});
    // Skewed draws: some rows repeat many times, others never appear.
    torch::Tensor index = (torch::rand({c.n}).pow(3) * c.rows).to(torch::kInt64).clamp_max(c.rows - 1);
    torch::Tensor ref_table = table.clone().requires_grad_(true), got_table = table.clone().requires_grad_(true);
    torch::Tensor ref = ref_table.index_select(0, index), got = gather_rows(got_table, index);
    EXPECT_TRUE(torch::equal(got, ref)) << what;
    torch::Tensor upstream = torch::randn({c.n, c.cols});
    (ref * upstream).sum().backward();
    (got * upstream).sum().backward();
    const double scale = std::max(1.0, ref_table.grad().abs().max().item<double>());
    EXPECT_LE((got_table.grad() - ref_table.grad()).abs().max().item<double>(), 1e-6 * scale) << what;
    // Without a gradient to build: the same rows, no graph.
    torch::Tensor plain = gather_rows(table, index);
    EXPECT_FALSE(plain.requires_grad());
    EXPECT_TRUE(torch::equal(plain, ref.detach())) << what;
  }
}

TEST(GatherRows, RefusesIndicesOutsideTheTableAndOtherTypes) {
  torch::Tensor table = torch::randn({4, 3});
  EXPECT_THROW(gather_rows(table, torch::tensor({0, 4}, torch::kInt64)), Error);
  EXPECT_THROW(gather_rows(table, torch::tensor({-1}, torch::kInt64)), Error);
  EXPECT_THROW(gather_rows(table, torch::tensor({0, 1}, torch::kInt32)), Error);
  EXPECT_THROW(gather_rows(table.to(torch::kFloat64), torch::tensor({0}, torch::kInt64)), Error);
  EXPECT_EQ(gather_rows(table, torch::zeros({0}, torch::kInt64)).sizes(), (std::vector<int64_t>{0, 3}));
}

}  // namespace
}  // namespace pace::nn

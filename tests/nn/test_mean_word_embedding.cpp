// nn::mean_word_embedding against the same mean through LibTorch's operators (Embedding's rows
// times the presence mask, summed over the words, divided by the count clamped at 1): the
// values bit for bit where LibTorch's order is known (8 or 16 wide, up to 16 words),
// within rounding elsewhere, the table's gradient within a float sum's rounding, over instructions of
// every length from padding alone to every word present, with repeated words.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.h"
#include "nn/mean_word_embedding.h"

namespace pace::nn {
namespace {

torch::Tensor reference_mean(const torch::Tensor& table, const torch::Tensor& ids) {
  torch::Tensor present = (ids > 0).to(torch::kFloat32).unsqueeze(2);
  torch::Tensor words = torch::embedding(table, ids);
  return (words * present).sum(1) / present.sum(1).clamp_min(1.0);
}

// ids [N, L]: row n has n % (L + 1) present words (drawn from a small vocabulary, so that words
// repeat within and across rows), the rest padding, shuffled among the positions.
torch::Tensor instruction_ids(int64_t N, int64_t L, int64_t V, uint64_t seed) {
  torch::manual_seed(seed);
  torch::Tensor ids = torch::randint(1, V, {N, L}, torch::kInt64);
  for (int64_t n = 0; n < N; ++n) {
    const int64_t present = n % (L + 1);
    torch::Tensor order = torch::randperm(L, torch::kInt64);
    for (int64_t l = present; l < L; ++l) ids[n][order[l].item<int64_t>()] = 0;
  }
  return ids;
}

// Embeddings 8 or 16 wide (the shipped configs': 16) and up to 16 words (the shipped
// max_words): LibTorch's sum runs one vector's lanes in the order mean_word_embedding.cpp
// follows, so the bits agree.
TEST(MeanWordEmbedding, ValuesEqualTheReferenceBitForBit) {
  for (const auto& [N, L, V, D] : std::vector<std::array<int64_t, 4>>{
           {1, 1, 2, 8}, {37, 16, 9, 16}, {256, 16, 1025, 16}, {50, 5, 40, 16}, {20, 12, 70, 8}, {9, 3, 5, 8}}) {
    const torch::Tensor table = torch::randn({V, D}), ids = instruction_ids(N, L, V, static_cast<uint64_t>(N + L));
    const torch::Tensor got = mean_word_embedding(table, ids), want = reference_mean(table, ids);
    ASSERT_EQ(got.sizes(), want.sizes());
    EXPECT_TRUE(torch::equal(got, want)) << N << "x" << L << "x" << D << ": max difference "
                                         << (got - want).abs().max().item<double>();
  }
}

// Other widths and longer instructions (LibTorch groups lanes and rows by the sizes): within a
// float sum's rounding.
TEST(MeanWordEmbedding, ValuesCloseToTheReferenceAtOtherSizes) {
  for (const auto& [N, L, V, D] : std::vector<std::array<int64_t, 4>>{
           {50, 5, 40, 33}, {20, 64, 70, 7}, {9, 3, 5, 1}, {6, 100, 30, 16}, {20, 64, 70, 32}, {20, 12, 70, 32}}) {
    const torch::Tensor table = torch::randn({V, D}), ids = instruction_ids(N, L, V, static_cast<uint64_t>(N + L));
    const torch::Tensor got = mean_word_embedding(table, ids), want = reference_mean(table, ids);
    EXPECT_TRUE(torch::allclose(got, want, 1e-6, 1e-6)) << N << "x" << L << "x" << D;
    EXPECT_LT((got - want).abs().max().item<double>(), 1e-5) << N << "x" << L << "x" << D;
  }
}

TEST(MeanWordEmbedding, PaddingAloneHasMeanZero) {
  const torch::Tensor table = torch::randn({5, 3});
  const torch::Tensor out = mean_word_embedding(table, torch::zeros({2, 4}, torch::kInt64));
  EXPECT_TRUE(torch::equal(out, torch::zeros({2, 3})));
}

TEST(MeanWordEmbedding, TableGradientMatchesAutograd) {
  for (const auto& [N, L, V, D] :
       std::vector<std::array<int64_t, 4>>{{37, 16, 9, 16}, {256, 16, 1025, 16}, {50, 5, 40, 33}}) {
    const torch::Tensor ids = instruction_ids(N, L, V, 3);
    const torch::Tensor start = torch::randn({V, D}), weight = torch::randn({N, D});
    torch::Tensor a = start.clone().requires_grad_(true), b = start.clone().requires_grad_(true);
    (mean_word_embedding(a, ids) * weight).sum().backward();
    (reference_mean(b, ids) * weight).sum().backward();
    const torch::Tensor diff = (a.grad() - b.grad()).abs();
    EXPECT_LE((diff - 1e-6 * b.grad().abs()).max().item<double>(), 1e-6) << N << "x" << L;
    // The padding row gets no gradient in either.
    EXPECT_EQ(a.grad()[0].abs().max().item<double>(), 0.0);
    EXPECT_EQ(b.grad()[0].abs().max().item<double>(), 0.0);
  }
}

TEST(MeanWordEmbedding, RejectsWordsOutsideTheTable) {
  const torch::Tensor table = torch::randn({4, 2});
  EXPECT_THROW(mean_word_embedding(table, torch::full({1, 2}, 4, torch::kInt64)), Error);
  EXPECT_THROW(mean_word_embedding(table, torch::full({1, 2}, -1, torch::kInt64)), Error);
  EXPECT_THROW(mean_word_embedding(table, torch::zeros({3}, torch::kInt64)), Error);
}

TEST(MeanWordEmbedding, NoGraphWithoutGradient) {
  const torch::Tensor table = torch::randn({6, 3}).requires_grad_(true);
  torch::NoGradGuard no_grad;
  EXPECT_FALSE(mean_word_embedding(table, torch::ones({2, 2}, torch::kInt64)).requires_grad());
}

}  // namespace
}  // namespace pace::nn

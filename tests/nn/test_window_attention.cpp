// nn::window_attention against the same attention written in LibTorch operators (head
// transposes, batched matmuls, masked fill, softmax): values, and gradients of q, k and v,
// for head widths the kernel specialises (8, 16) and one it does not (6), all queries or the
// centre alone, strided views of a fused projection, and windows whose keys are all padding.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <limits>

#include "nn/window_attention.h"

namespace pace::nn {
namespace {

torch::Tensor reference(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const torch::Tensor& pad, int64_t heads) {
  const int64_t N = q.size(0), Q = q.size(1), W = k.size(1), F = q.size(2), d = F / heads;
  auto split = [&](const torch::Tensor& t) { return t.reshape({N, t.size(1), heads, d}).transpose(1, 2); };
  torch::Tensor scores = torch::matmul(split(q), split(k).transpose(-2, -1))
                             .masked_fill(pad.view({N, 1, 1, W}), -std::numeric_limits<float>::infinity());
  return torch::matmul(torch::softmax(scores, -1), split(v)).transpose(1, 2).reshape({N, Q, F});
}

struct Case {
  int64_t windows, queries, keys, heads, head_dim;
};

TEST(WindowAttention, EqualsLibTorchAttentionInValuesAndGradients) {
  torch::manual_seed(7);
  for (const Case& c : {Case{9, 17, 17, 4, 16}, Case{9, 1, 17, 4, 16}, Case{5, 5, 5, 2, 8}, Case{4, 3, 7, 2, 6},
                        Case{3, 11, 11, 1, 64}}) {
    SCOPED_TRACE(testing::Message() << "N " << c.windows << " Q " << c.queries << " W " << c.keys << " H "
                                    << c.heads << " d " << c.head_dim);
    const int64_t F = c.heads * c.head_dim;
    // q alone, k and v as views of one fused [N, W, 2F] projection (last dimension contiguous).
    torch::Tensor q = torch::randn({c.windows, c.queries, F}).requires_grad_(true);
    torch::Tensor kv = torch::randn({c.windows, c.keys, 2 * F}).requires_grad_(true);
    torch::Tensor pad = torch::rand({c.windows, c.keys}) < 0.3;
    pad.select(1, c.keys / 2).fill_(false);  // one real key per window
    torch::Tensor weights = torch::randn({c.windows, c.queries, F});
    auto parts = kv.chunk(2, -1);
    torch::Tensor fast = window_attention(q, parts[0], parts[1], pad, c.heads);
    (fast * weights).sum().backward();
    torch::Tensor fast_gq = q.grad().clone(), fast_gkv = kv.grad().clone();
    q.mutable_grad().reset();
    kv.mutable_grad().reset();
    auto ref_parts = kv.chunk(2, -1);
    torch::Tensor slow = reference(q, ref_parts[0], ref_parts[1], pad, c.heads);
    (slow * weights).sum().backward();
    ASSERT_EQ(fast.sizes(), slow.sizes());
    EXPECT_TRUE(torch::allclose(fast, slow, 1e-5, 1e-5)) << (fast - slow).abs().max().item<float>();
    EXPECT_TRUE(torch::allclose(fast_gq, q.grad(), 1e-4, 1e-5)) << (fast_gq - q.grad()).abs().max().item<float>();
    EXPECT_TRUE(torch::allclose(fast_gkv, kv.grad(), 1e-4, 1e-5))
        << (fast_gkv - kv.grad()).abs().max().item<float>();
    // Without a gradient (labelling) the same values.
    torch::NoGradGuard no_grad;
    EXPECT_TRUE(torch::equal(window_attention(q, parts[0], parts[1], pad, c.heads), fast.detach()));
  }
}

TEST(WindowAttention, PaddingKeysGetNoWeightAndAllPaddingGivesNaN) {
  torch::manual_seed(3);
  torch::NoGradGuard no_grad;
  const int64_t N = 2, W = 5, F = 8, H = 2;
  torch::Tensor q = torch::randn({N, W, F}), k = torch::randn({N, W, F}), v = torch::randn({N, W, F});
  torch::Tensor pad = torch::zeros({N, W}, torch::kBool);
  pad[0][1] = true;
  pad[1].fill_(true);  // window 1: nothing to attend to
  torch::Tensor out = window_attention(q, k, v, pad, H);
  // Changing a padding key's value changes nothing.
  torch::Tensor v2 = v.clone();
  v2[0][1] += 100.0f;
  EXPECT_TRUE(torch::allclose(window_attention(q, k, v2, pad, H)[0], out[0]));
  EXPECT_TRUE(torch::isnan(out[1]).all().item<bool>());
  EXPECT_FALSE(torch::isnan(out[0]).any().item<bool>());
}

TEST(WindowAttention, BadShapesAreErrors) {
  torch::Tensor q = torch::randn({2, 3, 8}), k = torch::randn({2, 4, 8});
  torch::Tensor pad = torch::zeros({2, 4}, torch::kBool);
  EXPECT_THROW(window_attention(q, k, k, pad, 3), std::exception);                        // 8 / 3
  EXPECT_THROW(window_attention(q, k, torch::randn({2, 5, 8}), pad, 2), std::exception);  // v's tokens
  EXPECT_THROW(window_attention(q, k, k, torch::zeros({2, 3}, torch::kBool), 2), std::exception);
  EXPECT_THROW(window_attention(q.to(torch::kFloat64), k, k, pad, 2), std::exception);
}

}  // namespace
}  // namespace pace::nn

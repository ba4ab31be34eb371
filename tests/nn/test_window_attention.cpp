// nn::window_attention against the same attention written in LibTorch operators (head
// transposes, batched matmuls, masked fill, softmax): values, and gradients of q, k and v,
// for head widths the kernel specialises (8, 16, 32) and others (6, 64), all queries or the
// centre alone, strided views of a fused projection, a copied non-contiguous input, windows
// whose keys are all padding and scores that are NaN (NaN rows, as LibTorch gives), at one
// thread and at two (windows split over LibTorch's pool).
#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <vector>

#include "nn/window_attention.h"
#include "nn/window_attention_kernel.h"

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
                        Case{3, 11, 11, 1, 64}, Case{70, 9, 9, 2, 32}}) {
    SCOPED_TRACE(testing::Message() << "N " << c.windows << " Q " << c.queries << " W " << c.keys << " H " << c.heads
                                    << " d " << c.head_dim);
    const int64_t F = c.heads * c.head_dim;
    // q a view into a wider tensor, k and v views of one fused [N, W, 2F] projection (last
    // dimension contiguous, other strides not).
    torch::Tensor q_store = torch::randn({c.windows, c.queries, F + 5}).requires_grad_(true);
    torch::Tensor q = q_store.narrow(2, 2, F);
    torch::Tensor kv = torch::randn({c.windows, c.keys, 2 * F}).requires_grad_(true);
    torch::Tensor pad = torch::rand({c.windows, c.keys}) < 0.3;
    pad.select(1, c.keys / 2).fill_(false);  // one real key per window
    torch::Tensor weights = torch::randn({c.windows, c.queries, F});
    auto parts = kv.chunk(2, -1);
    torch::Tensor fast = window_attention(q, parts[0], parts[1], pad, c.heads);
    (fast * weights).sum().backward();
    torch::Tensor fast_gq = q_store.grad().clone(), fast_gkv = kv.grad().clone();
    q_store.mutable_grad().reset();
    kv.mutable_grad().reset();
    auto ref_parts = kv.chunk(2, -1);
    torch::Tensor slow = reference(q, ref_parts[0], ref_parts[1], pad, c.heads);
    (slow * weights).sum().backward();
    ASSERT_EQ(fast.sizes(), slow.sizes());
    EXPECT_TRUE(torch::allclose(fast, slow, 1e-5, 1e-5)) << (fast - slow).abs().max().item<float>();
    EXPECT_TRUE(torch::allclose(fast_gq, q_store.grad(), 1e-4, 1e-5))
        << (fast_gq - q_store.grad()).abs().max().item<float>();
    EXPECT_TRUE(torch::allclose(fast_gkv, kv.grad(), 1e-4, 1e-5)) << (fast_gkv - kv.grad()).abs().max().item<float>();
    // Without a gradient (labelling) the same values; at two threads (windows split over
    // LibTorch's pool) the same bits; a non-contiguous last dimension is copied first.
    torch::NoGradGuard no_grad;
    EXPECT_TRUE(torch::equal(window_attention(q, parts[0], parts[1], pad, c.heads), fast.detach()));
    torch::set_num_threads(2);
    EXPECT_TRUE(torch::equal(window_attention(q, parts[0], parts[1], pad, c.heads), fast.detach()));
    torch::set_num_threads(1);
    torch::Tensor k_strided = parts[0].transpose(1, 2).contiguous().transpose(1, 2);  // stride(2) != 1
    ASSERT_NE(k_strided.stride(2), 1);
    EXPECT_TRUE(torch::equal(window_attention(q, k_strided, parts[1], pad, c.heads), fast.detach()));
  }
}

TEST(WindowAttention, AllPaddingOrNaNScoresGiveNaNRowsAsLibTorchDoes) {
  torch::manual_seed(5);
  const int64_t N = 4, W = 5, F = 8, H = 2;
  torch::Tensor q = torch::randn({N, W, F}), k = torch::randn({N, W, F}), v = torch::randn({N, W, F});
  k[2][3][1] = std::numeric_limits<float>::quiet_NaN();  // window 2, head 0: key 3's scores are NaN
  torch::Tensor pad = torch::zeros({N, W}, torch::kBool);
  pad[0][1] = true;
  pad[1].fill_(true);  // window 1: nothing to attend to
  for (auto* t : {&q, &k, &v}) t->requires_grad_(true);
  torch::Tensor fast = window_attention(q, k, v, pad, H);
  torch::Tensor slow = reference(q, k, v, pad, H);
  EXPECT_TRUE(torch::allclose(fast, slow, 1e-5, 1e-5, /*equal_nan=*/true));
  EXPECT_TRUE(torch::isnan(fast[1]).all().item<bool>());
  EXPECT_TRUE(torch::isnan(fast[2].narrow(1, 0, F / H)).all().item<bool>());  // head 0 of window 2
  EXPECT_FALSE(torch::isnan(fast[2].narrow(1, F / H, F / H)).any().item<bool>());
  EXPECT_FALSE(torch::isnan(fast[0]).any().item<bool>());
  torch::Tensor weights = torch::randn({N, W, F});
  auto grads = [&](const torch::Tensor& out) {
    (out * weights).sum().backward();
    std::vector<torch::Tensor> g;
    for (auto* t : {&q, &k, &v}) {
      g.push_back(t->grad().clone());
      t->mutable_grad().reset();
    }
    return g;
  };
  auto fast_grads = grads(fast), slow_grads = grads(slow);
  for (size_t i = 0; i < 3; ++i) {
    // The healthy window's gradients agree. The all-padding window's are NaN here, for q and
    // k too, where LibTorch's masked fill hands q and k zeros (window_attention_kernel.h);
    // v's is NaN on both sides.
    EXPECT_TRUE(torch::allclose(fast_grads[i][0], slow_grads[i][0], 1e-4, 1e-5)) << "input " << i;
    EXPECT_TRUE(torch::isnan(fast_grads[i][1]).any().item<bool>()) << "input " << i;
  }
  EXPECT_TRUE(torch::isnan(slow_grads[2][1]).any().item<bool>());
  // Changing a padding key's value changes nothing.
  torch::NoGradGuard no_grad;
  torch::Tensor v2 = v.detach().clone();
  v2[0][1] += 100.0f;
  EXPECT_TRUE(torch::allclose(window_attention(q, k, v2, pad, H)[0], fast[0].detach()));
}

TEST(WindowAttention, SecondDerivativeIsRefused) {
  torch::Tensor q = torch::randn({2, 3, 4}, torch::requires_grad()), k = torch::randn({2, 3, 4});
  torch::Tensor out = window_attention(q, k, k, torch::zeros({2, 3}, torch::kBool), 2);
  EXPECT_THROW(torch::autograd::grad({out.sum()}, {q}, {}, /*retain_graph=*/true, /*create_graph=*/true),
               std::exception);
  EXPECT_NO_THROW(torch::autograd::grad({out.sum()}, {q}));
}

TEST(WindowAttention, BadShapesAreErrors) {
  torch::Tensor q = torch::randn({2, 3, 8}), k = torch::randn({2, 4, 8});
  torch::Tensor pad = torch::zeros({2, 4}, torch::kBool);
  EXPECT_THROW(window_attention(q, k, k, pad, 3), std::exception);                        // 8 / 3
  EXPECT_THROW(window_attention(q, k, torch::randn({2, 5, 8}), pad, 2), std::exception);  // v's tokens
  EXPECT_THROW(window_attention(q, k, k, torch::zeros({2, 3}, torch::kBool), 2), std::exception);
  EXPECT_THROW(window_attention(q.to(torch::kFloat64), k, k, pad, 2), std::exception);
}

// window_attention_unfolded against window_attention over the stored windows it describes
// (the per-frame projection unfolded, the per-position one added, q scaled): the same bits,
// every query or one, with and without padding, at one thread and at two.
TEST(WindowAttention, UnfoldedProjectionsGiveTheBitsOfTheStoredWindows) {
  torch::manual_seed(11);
  torch::NoGradGuard no_grad;
  for (int threads : {1, 2}) {
    at::set_num_threads(threads);
    for (const Case& c : {Case{0, 0, 17, 4, 16}, Case{0, 0, 5, 2, 8}, Case{0, 0, 7, 3, 6}}) {
      const int64_t C = 3, L = 23, W = c.keys, F = c.heads * c.head_dim, N = C * L;
      SCOPED_TRACE(testing::Message() << "threads " << threads << " W " << W << " F " << F);
      // A per-frame projection that is a view of a wider tensor (strided frames).
      torch::Tensor frames = torch::randn({C, L + W - 1, 3 * F + 4}).narrow(2, 1, 3 * F);
      torch::Tensor positions = torch::randn({W, 3 * F});
      const double scale = 1.0 / std::sqrt(static_cast<double>(c.head_dim));
      torch::Tensor qkv = (frames.unfold(1, W, 1).permute({0, 1, 3, 2}) + positions).reshape({N, W, 3 * F});
      auto parts = qkv.chunk(3, -1);
      for (bool padded : {false, true}) {
        torch::Tensor pad = padded ? torch::rand({N, W}) < 0.3 : torch::zeros({N, W}, torch::kBool);
        pad.select(1, W / 2).fill_(false);
        torch::Tensor all = window_attention(parts[0] * scale, parts[1], parts[2], pad, c.heads);
        EXPECT_TRUE(torch::equal(window_attention_unfolded(frames, positions, scale, pad, c.heads), all));
        const int64_t centre = W / 2;
        torch::Tensor one = window_attention(parts[0].narrow(1, centre, 1) * scale, parts[1], parts[2], pad, c.heads);
        EXPECT_TRUE(torch::equal(window_attention_unfolded(frames, positions, scale, pad, c.heads, centre), one));
      }
    }
  }
  at::set_num_threads(1);
}

TEST(WindowAttention, UnfoldedProjectionsRefuseGradientsAndBadShapes) {
  torch::Tensor frames = torch::randn({2, 10, 24}), positions = torch::randn({5, 24});
  torch::Tensor pad = torch::zeros({12, 5}, torch::kBool);
  EXPECT_NO_THROW(window_attention_unfolded(frames, positions, 0.5, pad, 2));
  EXPECT_THROW(window_attention_unfolded(frames.clone().requires_grad_(true), positions, 0.5, pad, 2), std::exception);
  EXPECT_THROW(window_attention_unfolded(frames, torch::randn({5, 21}), 0.5, pad, 2), std::exception);  // width
  EXPECT_THROW(window_attention_unfolded(frames, positions, 0.5, pad, 3), std::exception);              // 8 / 3
  EXPECT_THROW(window_attention_unfolded(frames, positions, 0.5, torch::zeros({10, 5}, torch::kBool), 2),
               std::exception);                                                                          // windows
  EXPECT_THROW(window_attention_unfolded(frames, torch::randn({11, 24}), 0.5, pad, 2), std::exception);  // W > frames
  EXPECT_THROW(window_attention_unfolded(frames, positions, 0.5, pad, 2, 5), std::exception);            // query token
}

// The backward pass reads stored windows only: a computed one (position rows, a scale, groups)
// is refused, not read as if it were stored.
TEST(WindowAttention, BackwardRefusesComputedWindows) {
  const WindowAttentionShape s{1, 2, 2, 1, 4};
  std::vector<float> x(8, 1.0f), probs(4, 0.5f), grad(8, 1.0f), gq(8), gk(8), gv(8);
  const TokenArray plain{x.data(), 8, 4};
  EXPECT_NO_THROW(
      window_attention_backward(plain, plain, plain, probs.data(), grad.data(), s, gq.data(), gk.data(), gv.data()));
  TokenArray scaled = plain;
  scaled.scale = 0.5f;
  EXPECT_THROW(
      window_attention_backward(scaled, plain, plain, probs.data(), grad.data(), s, gq.data(), gk.data(), gv.data()),
      std::exception);
  TokenArray positioned = plain;
  positioned.position = x.data();
  positioned.position_stride = 4;
  EXPECT_THROW(window_attention_backward(plain, positioned, plain, probs.data(), grad.data(), s, gq.data(), gk.data(),
                                         gv.data()),
               std::exception);
}

}  // namespace
}  // namespace pace::nn

// nn::fused_mlp (nn/mlp_kernel.h's GEMMs and fused bias + GELU passes) against LibTorch's
// autograd on the same weights, the reference: GELU and its derivative element by element,
// then whole MLPs' outputs and the gradients of their input, weights and biases, for several
// shapes (batch 1, odd widths, no hidden layer, three hidden layers).
//
// Tolerances. GELU: |fused - LibTorch| <= 2e-6 + 2e-6 |LibTorch| (the erf approximation's
// 1.5e-7 absolute error, times |z| / 2, plus a float rounding or two; the tanh approximation
// of GELU differs by up to ~5e-4 and fails it). MLPs: max |fused - LibTorch| below 1e-5 of
// the larger of 1 and the tensor's largest magnitude, for the output and every gradient (the
// GEMMs sum up to 376 products in another order than addmm's and add the bias after the
// product; a wrong transpose, a missing bias gradient or a derivative off by 1e-3 fails it).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.h"
#include "nn/fused_mlp.h"
#include "nn/mlp.h"
#include "nn/mlp_kernel.h"

namespace pace::nn {
namespace {

TEST(FusedMlpKernel, GeluAndItsDerivativeMatchLibTorch) {
  torch::Tensor z = torch::cat(
      {torch::linspace(-12.0, 12.0, 20001), torch::randn({4096}) * 3.0,
       torch::tensor({0.0f, -0.0f, 1e-30f, -1e-30f, 1e-4f, -1e-4f, 50.0f, -50.0f, 1e4f, -1e4f, 3e38f, -3e38f})});
  const int64_t n = z.numel();
  torch::Tensor bias = torch::zeros({n});
  torch::Tensor value = z.clone(), derivative = torch::empty({n});
  bias_gelu(value.data_ptr<float>(), 1, n, n, bias.data_ptr<float>(), derivative.data_ptr<float>());
  torch::Tensor ref_value = torch::gelu(z);
  torch::Tensor ref_derivative = torch::gelu_backward(torch::ones_like(z), z);
  auto worst = [](const torch::Tensor& got, const torch::Tensor& want) {
    return ((got - want).abs() - 2e-6 * want.abs()).max().item<double>();
  };
  EXPECT_LE(worst(value, ref_value), 2e-6);
  EXPECT_LE(worst(derivative, ref_derivative), 2e-6);
  // Without a bias, without the derivative (the sampler's form): the same values, bit for bit.
  torch::Tensor plain = z.clone();
  bias_gelu(plain.data_ptr<float>(), 1, n, n, nullptr, nullptr);
  EXPECT_TRUE(torch::equal(plain, value));
  // NaN stays NaN.
  torch::Tensor nan = torch::full({3}, std::numeric_limits<float>::quiet_NaN());
  bias_gelu(nan.data_ptr<float>(), 1, 3, 3, nullptr, nullptr);
  EXPECT_TRUE(torch::isnan(nan).all().item<bool>());
}

// max |got - want| relative to the larger of 1 and max |want|: a float sum's rounding scales
// with the magnitude of the tensor it belongs to, not with each element's own (a weight
// gradient element near zero is a sum of large products that cancel).
double scaled_error(const torch::Tensor& got, const torch::Tensor& want) {
  return (got - want).abs().max().item<double>() / std::max(1.0, want.abs().max().item<double>());
}
constexpr double kMlpTolerance = 1e-5;

struct Shape {
  int64_t rows, in;
  std::vector<int64_t> hidden;
  int64_t out;
};

TEST(FusedMlp, OutputsAndGradientsMatchLibTorchAutograd) {
  torch::set_num_threads(1);
  const std::vector<Shape> shapes = {
      {1, 5, {7}, 3},              // batch 1, odd widths
      {376, 182, {256, 256}, 70},  // the policy's velocity MLP at a FACD step
      {64, 13, {}, 9},             // no hidden layer: one Linear
      {3, 17, {33, 9, 21}, 1},     // three hidden layers, one output
      {256, 9, {64}, 64},          // the encoder's state MLP
  };
  for (const Shape& s : shapes) {
    torch::manual_seed(7);
    Mlp reference(s.in, s.hidden, s.out);
    Mlp fused(s.in, s.hidden, s.out);
    {
      torch::NoGradGuard no_grad;
      for (auto& p : reference->parameters())
        p.normal_(0.0, 0.3);  // larger than the default init: GELU's curve matters
      auto target = fused->parameters();
      auto source = reference->parameters();
      for (size_t i = 0; i < source.size(); ++i) target[i].copy_(source[i]);
    }
    fused->set_fused(true);
    torch::Tensor x = torch::randn({s.rows, s.in});
    torch::Tensor x_ref = x.clone().requires_grad_(true), x_fused = x.clone().requires_grad_(true);
    torch::Tensor upstream = torch::randn({s.rows, s.out});
    torch::Tensor y_ref = reference->forward(x_ref), y_fused = fused->forward(x_fused);
    const std::string what = "shape rows " + std::to_string(s.rows) + " in " + std::to_string(s.in) + " hidden " +
                             std::to_string(s.hidden.size()) + " out " + std::to_string(s.out);
    ASSERT_EQ(y_fused.sizes(), y_ref.sizes()) << what;
    EXPECT_LT(scaled_error(y_fused, y_ref), kMlpTolerance) << what << ": output";
    (y_ref * upstream).sum().backward();
    (y_fused * upstream).sum().backward();
    EXPECT_LT(scaled_error(x_fused.grad(), x_ref.grad()), kMlpTolerance) << what << ": input gradient";
    auto ref_params = reference->named_parameters();
    auto fused_params = fused->named_parameters();
    for (const auto& p : ref_params) {
      const torch::Tensor& g_ref = p.value().grad();
      const torch::Tensor& g_fused = fused_params[p.key()].grad();
      ASSERT_TRUE(g_fused.defined()) << what << ": " << p.key();
      EXPECT_LT(scaled_error(g_fused, g_ref), kMlpTolerance) << what << ": " << p.key() << " gradient";
      RecordProperty(what + " " + p.key(), std::to_string(scaled_error(g_fused, g_ref)));
    }
  }
}

// The input as column blocks (the policy's head: [f(o); emb(tau); emb(g); a]) against
// LibTorch's cat and autograd: the output, the weights' gradients, and a gradient for exactly
// the blocks that require one, each equal to its columns of the reference's input gradient.
TEST(FusedMlp, ColumnBlocksGetTheGradientsOfTheirColumns) {
  torch::set_num_threads(1);
  struct BlockCase {
    int64_t rows;
    std::vector<int64_t> widths;
    std::vector<bool> grad;
    std::vector<int64_t> hidden;
  };
  const std::vector<BlockCase> cases = {
      {376, {64, 32, 16, 70}, {true, false, true, false}, {256, 256}},  // the policy's velocity MLP
      {5, {3, 1, 4}, {false, true, false}, {7}},
      {9, {6, 5}, {true, true}, {}},  // no hidden layer
      {4, {2, 3}, {false, false}, {8, 3}},  // no input gradient at all: only the weights'
  };
  for (const BlockCase& c : cases) {
    torch::manual_seed(11);
    int64_t in = 0;
    for (int64_t w : c.widths) in += w;
    Mlp mlp(in, c.hidden, 6);
    {
      torch::NoGradGuard no_grad;
      for (auto& p : mlp->parameters()) p.normal_(0.0, 0.3);
    }
    std::vector<torch::Tensor> ref_blocks, fused_blocks;
    for (size_t i = 0; i < c.widths.size(); ++i) {
      torch::Tensor b = torch::randn({c.rows, c.widths[i]});
      ref_blocks.push_back(b.clone().requires_grad_(c.grad[i]));
      fused_blocks.push_back(b.clone().requires_grad_(c.grad[i]));
    }
    const std::string what = "rows " + std::to_string(c.rows) + ", " + std::to_string(c.widths.size()) + " blocks";
    torch::Tensor upstream = torch::randn({c.rows, 6});
    torch::Tensor y_ref = mlp->forward(torch::cat(ref_blocks, 1));
    (y_ref * upstream).sum().backward();
    std::vector<torch::Tensor> ref_grads;
    for (auto& p : mlp->parameters()) {
      ref_grads.push_back(p.grad().clone());
      p.mutable_grad() = torch::Tensor();
    }
    torch::Tensor y_fused = fused_mlp(fused_blocks, mlp->weights(), mlp->biases());
    EXPECT_LT(scaled_error(y_fused, y_ref), kMlpTolerance) << what << ": output";
    (y_fused * upstream).sum().backward();
    const auto params = mlp->parameters();
    for (size_t i = 0; i < params.size(); ++i)
      EXPECT_LT(scaled_error(params[i].grad(), ref_grads[i]), kMlpTolerance) << what << ": parameter " << i;
    for (size_t i = 0; i < c.widths.size(); ++i) {
      EXPECT_EQ(fused_blocks[i].grad().defined(), c.grad[i]) << what << ": block " << i;
      if (c.grad[i]) {
        EXPECT_LT(scaled_error(fused_blocks[i].grad(), ref_blocks[i].grad()), kMlpTolerance) << what << ": block " << i;
      }
    }
  }
  // Blocks whose rows or widths do not make the first layer's input are refused.
  Mlp mlp(5, std::vector<int64_t>{4}, 2);
  EXPECT_THROW(fused_mlp({torch::randn({3, 2}), torch::randn({3, 2})}, mlp->weights(), mlp->biases()), Error);
  EXPECT_THROW(fused_mlp({torch::randn({3, 2}), torch::randn({4, 3})}, mlp->weights(), mlp->biases()), Error);
}

TEST(FusedMlp, SameInputsGiveTheSameBitsAndInferenceBuildsNoGraph) {
  torch::manual_seed(2);
  Mlp mlp(11, std::vector<int64_t>{32, 32}, 6);
  mlp->set_fused(true);
  torch::Tensor x = torch::randn({19, 11});
  torch::Tensor a = mlp->forward(x);
  torch::Tensor b = mlp->forward(x);
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_TRUE(a.requires_grad());
  {
    torch::NoGradGuard no_grad;
    torch::Tensor c = mlp->forward(x);
    EXPECT_FALSE(c.requires_grad());
    EXPECT_TRUE(torch::equal(c, a.detach()));  // the inference pass computes the same values
  }
  // A leading batch shape is flattened around the operator.
  EXPECT_EQ(mlp->forward(torch::randn({2, 3, 11})).sizes(), (std::vector<int64_t>{2, 3, 6}));
}

TEST(FusedMlp, OnlyAPlainMlpCanBeFusedAndThereIsNoSecondDerivative) {
  Mlp with_norm(4, std::vector<int64_t>{8}, 2, /*layer_norm=*/true);
  EXPECT_THROW(with_norm->set_fused(true), Error);
  Mlp mlp(4, std::vector<int64_t>{8}, 2);
  mlp->set_fused(true);
  torch::Tensor x = torch::randn({3, 4}, torch::requires_grad());
  torch::Tensor y = mlp->forward(x).sum();
  EXPECT_ANY_THROW(torch::autograd::grad({y}, {x}, {}, /*retain_graph=*/true, /*create_graph=*/true));
}

}  // namespace
}  // namespace pace::nn

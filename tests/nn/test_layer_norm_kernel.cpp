// nn/layer_norm_kernel.h against torch::nn::LayerNorm and its autograd on the same inputs: the
// output, the input's gradient and gamma's and beta's, within 1e-5 of their scale (the row
// statistics are summed in double here, in float there; a row offset by 50 carries its float
// rounding, 50 x 2^-24 = 3e-6, into x - mean on both sides), over rows of widths the policy's
// encoder uses and odd ones, with rows of large offset and nearly constant rows; and an
// in-place backward (grad_x on grad_y) equal to the out-of-place one.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "nn/layer_norm_kernel.h"

namespace pace::nn {
namespace {

double max_error(const torch::Tensor& got, const torch::Tensor& want) {
  const double scale = std::max(1.0, want.abs().max().item<double>());
  return (got - want).abs().max().item<double>() / scale;
}

TEST(LayerNormKernel, ForwardAndBackwardMatchLibTorch) {
  torch::manual_seed(3);
  struct Case {
    int64_t rows, cols;
  };
  for (const Case c : {Case{128, 64}, Case{1, 64}, Case{37, 5}, Case{256, 192}}) {
    const std::string what = std::to_string(c.rows) + " x " + std::to_string(c.cols);
    torch::nn::LayerNorm norm(torch::nn::LayerNormOptions({c.cols}));
    {
      torch::NoGradGuard no_grad;
      norm->weight.normal_(1.0, 0.3);
      norm->bias.normal_(0.0, 0.3);
    }
    // Rows of every kind: unit scale, a large offset, nearly constant.
    torch::Tensor x = torch::randn({c.rows, c.cols});
    x.slice(0, 0, c.rows / 3).add_(50.0);
    x.slice(0, c.rows / 3, c.rows / 2).mul_(1e-3);
    torch::Tensor upstream = torch::randn({c.rows, c.cols});
    torch::Tensor x_ref = x.clone().requires_grad_(true);
    torch::Tensor y_ref = norm->forward(x_ref);
    (y_ref * upstream).sum().backward();

    torch::Tensor y = torch::empty_like(x), x_hat = torch::empty_like(x), rstd = torch::empty({c.rows});
    layer_norm_forward(x.data_ptr<float>(), c.rows, c.cols, norm->weight.data_ptr<float>(),
                       norm->bias.data_ptr<float>(), static_cast<float>(norm->options.eps()), y.data_ptr<float>(),
                       x_hat.data_ptr<float>(), rstd.data_ptr<float>());
    EXPECT_LE(max_error(y, y_ref.detach()), 1e-5) << what;
    torch::Tensor grad_x = torch::empty_like(x), grad_gamma = torch::full({c.cols}, 7.0f),
                  grad_beta = torch::full({c.cols}, 7.0f);  // written, not added
    layer_norm_backward(upstream.data_ptr<float>(), x_hat.data_ptr<float>(), rstd.data_ptr<float>(),
                        norm->weight.data_ptr<float>(), c.rows, c.cols, grad_x.data_ptr<float>(),
                        grad_gamma.data_ptr<float>(), grad_beta.data_ptr<float>());
    EXPECT_LE(max_error(grad_x, x_ref.grad()), 1e-5) << what;
    EXPECT_LE(max_error(grad_gamma, norm->weight.grad()), 1e-5) << what;
    EXPECT_LE(max_error(grad_beta, norm->bias.grad()), 1e-5) << what;

    torch::Tensor in_place = upstream.clone();
    layer_norm_backward(in_place.data_ptr<float>(), x_hat.data_ptr<float>(), rstd.data_ptr<float>(),
                        norm->weight.data_ptr<float>(), c.rows, c.cols, in_place.data_ptr<float>(),
                        grad_gamma.data_ptr<float>(), grad_beta.data_ptr<float>());
    EXPECT_TRUE(torch::equal(in_place, grad_x)) << what;
  }
}

}  // namespace
}  // namespace pace::nn

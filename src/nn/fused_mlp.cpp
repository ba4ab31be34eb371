#include "nn/fused_mlp.h"

#include "core/error.h"
#include "nn/mlp_kernel.h"

namespace pace::nn {

namespace {

torch::Tensor contiguous_float(const torch::Tensor& t, const char* what) {
  if (t.scalar_type() != torch::kFloat32 || !t.device().is_cpu()) {
    throw Error(std::string("fused MLP: ") + what + " must be a float CPU tensor");
  }
  return t.contiguous();
}

// The input's column blocks concatenated into one [rows, in] tensor (one block: itself).
torch::Tensor concatenated_input(torch::TensorList blocks) {
  if (blocks.size() == 1) return contiguous_float(blocks[0], "the input");
  int64_t in = 0;
  for (const auto& b : blocks) in += b.size(1);
  const int64_t rows = blocks[0].size(0);
  torch::Tensor x = torch::empty({rows, in}, blocks[0].options());
  float* px = x.data_ptr<float>();
  int64_t begin = 0;
  for (const auto& block : blocks) {
    const torch::Tensor b = contiguous_float(block, "an input block");
    const int64_t w = b.size(1);
    const float* pb = b.data_ptr<float>();
    for (int64_t r = 0; r < rows; ++r) std::copy(pb + r * w, pb + (r + 1) * w, px + r * in + begin);
    begin += w;
  }
  return x;
}

// Inputs flattened as [x_0 .. x_{B-1}, w_0 .. w_{L-1}, b_0 .. b_{L-1}] (the autograd function's
// inputs): the input's column blocks, then the layers' weights and biases.
class FusedMlpFunction : public torch::autograd::Function<FusedMlpFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, torch::TensorList x_blocks,
                               torch::TensorList weights_in, torch::TensorList biases_in) {
    const size_t L = weights_in.size();
    torch::Tensor x = concatenated_input(x_blocks);
    std::vector<torch::Tensor> weights, biases;
    for (size_t l = 0; l < L; ++l) {
      weights.push_back(contiguous_float(weights_in[l], "a weight"));
      biases.push_back(contiguous_float(biases_in[l], "a bias"));
    }
    const int64_t rows = x.size(0);
    const std::vector<DenseLayer> layers = dense_layers(weights, biases);
    // With a graph to build, keep every hidden activation and GELU derivative for the backward.
    const bool keep = ctx != nullptr;
    std::vector<torch::Tensor> hidden, derivative;
    std::vector<float*> hidden_ptr, derivative_ptr;
    for (size_t l = 0; l + 1 < L; ++l) {
      hidden.push_back(torch::empty({rows, layers[l].out}, x.options()));
      hidden_ptr.push_back(hidden.back().data_ptr<float>());
      if (keep) {
        derivative.push_back(torch::empty({rows, layers[l].out}, x.options()));
        derivative_ptr.push_back(derivative.back().data_ptr<float>());
      }
    }
    torch::Tensor out = torch::empty({rows, layers[L - 1].out}, x.options());
    mlp_forward(x.data_ptr<float>(), rows, layers, hidden_ptr, derivative_ptr, out.data_ptr<float>());
    if (keep) {
      std::vector<torch::Tensor> saved{x};
      saved.insert(saved.end(), weights.begin(), weights.end());
      saved.insert(saved.end(), biases.begin(), biases.end());
      saved.insert(saved.end(), hidden.begin(), hidden.end());
      saved.insert(saved.end(), derivative.begin(), derivative.end());
      ctx->save_for_backward(saved);
      ctx->saved_data["layers"] = static_cast<int64_t>(L);
      std::vector<int64_t> widths;
      for (const auto& b : x_blocks) widths.push_back(b.size(1));
      ctx->saved_data["block_widths"] = widths;
    }
    return out;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grad_outputs) {
    // Raw arithmetic on the saved tensors, not LibTorch operators: no graph, so a second
    // derivative (create_graph) would silently miss its terms.
    if (torch::GradMode::is_enabled()) throw Error("the fused MLP has no second derivative (create_graph)");
    const auto L = static_cast<size_t>(ctx->saved_data["layers"].toInt());
    const std::vector<torch::Tensor> saved = ctx->get_saved_variables();
    const torch::Tensor& x = saved[0];
    const std::vector<torch::Tensor> weights(saved.begin() + 1, saved.begin() + 1 + L);
    const std::vector<torch::Tensor> biases(saved.begin() + 1 + L, saved.begin() + 1 + 2 * L);
    std::vector<const float*> hidden, derivative;
    int64_t widest = 0;
    for (size_t l = 0; l + 1 < L; ++l) {
      hidden.push_back(saved[1 + 2 * L + l].data_ptr<float>());
      derivative.push_back(saved[1 + 2 * L + (L - 1) + l].data_ptr<float>());
      widest = std::max(widest, weights[l].size(0));
    }
    const int64_t rows = x.size(0);
    torch::Tensor grad_out = grad_outputs[0].contiguous();
    const std::vector<DenseLayer> layers = dense_layers(weights, biases);
    // A gradient for each block of the input that requires one (inputs 0 .. B-1).
    const std::vector<int64_t> widths = ctx->saved_data["block_widths"].toIntVector();
    torch::autograd::tensor_list grads;
    std::vector<InputGradBlock> grad_x;
    int64_t begin = 0;
    for (size_t i = 0; i < widths.size(); ++i) {
      if (ctx->needs_input_grad(i)) {
        grads.push_back(torch::empty({rows, widths[i]}, x.options()));
        grad_x.push_back({grads.back().data_ptr<float>(), begin, widths[i]});
      } else {
        grads.emplace_back();
      }
      begin += widths[i];
    }
    std::vector<torch::Tensor> grad_w, grad_b;
    std::vector<float*> grad_w_ptr, grad_b_ptr;
    for (size_t l = 0; l < L; ++l) {
      grad_w.push_back(torch::empty_like(weights[l]));
      grad_b.push_back(torch::empty_like(biases[l]));
      grad_w_ptr.push_back(grad_w.back().data_ptr<float>());
      grad_b_ptr.push_back(grad_b.back().data_ptr<float>());
    }
    torch::Tensor scratch = torch::empty({2 * rows * widest}, x.options());
    mlp_backward(x.data_ptr<float>(), rows, layers, hidden, derivative, grad_out.data_ptr<float>(), grad_x, grad_w_ptr,
                 grad_b_ptr, scratch.data_ptr<float>());
    grads.insert(grads.end(), grad_w.begin(), grad_w.end());
    grads.insert(grads.end(), grad_b.begin(), grad_b.end());
    return grads;
  }
};

}  // namespace

std::vector<DenseLayer> dense_layers(const std::vector<torch::Tensor>& weights,
                                     const std::vector<torch::Tensor>& biases) {
  std::vector<DenseLayer> layers;
  for (size_t l = 0; l < weights.size(); ++l)
    layers.push_back(
        {weights[l].data_ptr<float>(), biases[l].data_ptr<float>(), weights[l].size(1), weights[l].size(0)});
  return layers;
}

torch::Tensor fused_mlp(const std::vector<torch::Tensor>& x_blocks, const std::vector<torch::Tensor>& weights,
                        const std::vector<torch::Tensor>& biases) {
  if (weights.empty() || weights.size() != biases.size())
    throw Error("fused MLP: one bias per weight, at least one layer");
  int64_t in = 0;
  for (const auto& b : x_blocks) {
    if (b.dim() != 2 || b.size(0) != x_blocks[0].size(0)) throw Error("fused MLP: the input blocks must be [N, in_i]");
    in += b.size(1);
  }
  if (x_blocks.empty() || in != weights[0].size(1))
    throw Error("fused MLP: the input must be [N, in of the first layer]");
  for (size_t l = 0; l < weights.size(); ++l) {
    if (weights[l].dim() != 2 || biases[l].dim() != 1 || biases[l].size(0) != weights[l].size(0) ||
        (l > 0 && weights[l].size(1) != weights[l - 1].size(0))) {
      throw Error("fused MLP: layer " + std::to_string(l) + "'s weight and bias do not chain");
    }
  }
  auto requires = [](const torch::Tensor& t) { return t.requires_grad(); };
  const bool needs_graph = torch::GradMode::is_enabled() &&
                           (std::any_of(x_blocks.begin(), x_blocks.end(), requires) ||
                            std::any_of(weights.begin(), weights.end(), requires) ||
                            std::any_of(biases.begin(), biases.end(), requires));
  if (!needs_graph) {
    // Inference (the sampler, evaluation): no saved activations, no derivative pass.
    torch::NoGradGuard no_grad;
    return FusedMlpFunction::forward(nullptr, x_blocks, weights, biases);
  }
  return FusedMlpFunction::apply(torch::TensorList(x_blocks), torch::TensorList(weights), torch::TensorList(biases));
}

torch::Tensor fused_mlp(const torch::Tensor& x, const std::vector<torch::Tensor>& weights,
                        const std::vector<torch::Tensor>& biases) {
  if (x.dim() != 2) throw Error("fused MLP: the input must be [N, in of the first layer]");
  return fused_mlp(std::vector<torch::Tensor>{x}, weights, biases);
}

}  // namespace pace::nn

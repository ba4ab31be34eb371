#include "nn/mlp.h"

#include <cmath>
#include <map>
#include <utility>

#include "core/error.h"
#include "nn/fused_mlp.h"

namespace pace::nn {

MlpImpl::MlpImpl(int64_t in_dim, std::vector<int64_t> hidden_dims, int64_t out_dim, bool layer_norm, double dropout)
    : in_dim_(in_dim), out_dim_(out_dim), plain_(!layer_norm && dropout <= 0.0) {
  if (in_dim <= 0 || out_dim <= 0) {
    throw Error("MLP dimensions must be positive, got in " + std::to_string(in_dim) + " out " + std::to_string(out_dim));
  }
  torch::nn::Sequential seq;
  int64_t prev = in_dim;
  for (int64_t h : hidden_dims) {
    if (h <= 0) throw Error("MLP hidden dimension must be positive, got " + std::to_string(h));
    linears_.push_back(torch::nn::Linear(prev, h));
    seq->push_back(linears_.back());
    if (layer_norm) seq->push_back(torch::nn::LayerNorm(torch::nn::LayerNormOptions({h})));
    seq->push_back(torch::nn::GELU());
    if (dropout > 0.0) seq->push_back(torch::nn::Dropout(dropout));
    prev = h;
  }
  linears_.push_back(torch::nn::Linear(prev, out_dim));
  seq->push_back(linears_.back());
  layers_ = register_module("layers", seq);
}

torch::Tensor MlpImpl::forward(torch::Tensor x) {
  if (!fused_) return layers_->forward(x);
  // The fused operator reads [N, in]; a batch of any leading shape is flattened around it.
  if (x.dim() == 2) return fused_mlp(x, weights(), biases());
  std::vector<int64_t> shape = x.sizes().vec();
  shape.back() = out_dim_;
  return fused_mlp(x.reshape({-1, in_dim_}), weights(), biases()).reshape(shape);
}

void MlpImpl::set_fused(bool fused) {
  if (fused && !plain_) throw Error("only an MLP without LayerNorm and dropout can run fused");
  fused_ = fused;
}

std::vector<torch::Tensor> MlpImpl::weights() const {
  std::vector<torch::Tensor> out;
  for (const auto& l : linears_) out.push_back(l->weight);
  return out;
}

std::vector<torch::Tensor> MlpImpl::biases() const {
  std::vector<torch::Tensor> out;
  for (const auto& l : linears_) out.push_back(l->bias);
  return out;
}

torch::nn::Linear MlpImpl::first_linear() const {
  return torch::nn::Linear(layers_->ptr<torch::nn::LinearImpl>(0));
}

torch::nn::Linear MlpImpl::last_linear() const {
  return torch::nn::Linear(layers_->ptr<torch::nn::LinearImpl>(layers_->size() - 1));
}

torch::Tensor MlpImpl::hidden_after_first_linear(torch::Tensor pre_activation) {
  if (!has_hidden_layers()) throw Error("an MLP without hidden layers has no hidden activation");
  for (auto it = layers_->begin() + 1; it + 1 != layers_->end(); ++it) pre_activation = it->forward(pre_activation);
  return pre_activation;
}

void MlpImpl::zero_init_output() {
  torch::NoGradGuard no_grad;
  auto last = layers_->ptr(layers_->size() - 1)->as<torch::nn::Linear>();
  last->weight.zero_();
  last->bias.zero_();
}

torch::Tensor sinusoidal_embedding(const torch::Tensor& positions, int64_t dim, double max_period) {
  if (dim <= 0 || dim % 2 != 0) throw Error("sinusoidal embedding dimension must be even, got " + std::to_string(dim));
  const int64_t half = dim / 2;
  // freq_i = max_period^(-i/half), i = 0..half-1 (Vaswani et al. 2017): the same operators
  // every call, so their result is kept per thread and size (the policy's training step calls
  // this every step).
  thread_local std::map<std::pair<int64_t, double>, torch::Tensor> cached;
  torch::Tensor& freqs = cached[{dim, max_period}];
  if (!freqs.defined()) {
    torch::NoGradGuard no_grad;
    freqs = torch::exp(-std::log(max_period) * torch::arange(half, torch::TensorOptions().dtype(torch::kFloat32)) /
                       static_cast<double>(half));
  }
  torch::Tensor angles = positions.to(torch::kFloat32).reshape({-1, 1}) * freqs.reshape({1, -1});
  return torch::cat({torch::sin(angles), torch::cos(angles)}, 1);
}

}  // namespace pace::nn

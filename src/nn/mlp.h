#pragma once
// A plain multi-layer perceptron: Linear -> GELU -> ... -> Linear. Shared by the critic's
// branches and heads and, later, by the policy. Learning code only (includes LibTorch).
#include <torch/torch.h>

#include <cstdint>
#include <vector>

namespace pace::nn {

class MlpImpl : public torch::nn::Module {
 public:
  // hidden_dims may be empty (a single Linear). layer_norm adds a LayerNorm after each hidden
  // Linear, which keeps small-batch training stable without BatchNorm's batch dependence.
  MlpImpl(int64_t in_dim, std::vector<int64_t> hidden_dims, int64_t out_dim, bool layer_norm = false,
          double dropout = 0.0);
  torch::Tensor forward(torch::Tensor x);
  // Whether forward() runs as nn::fused_mlp (nn/fused_mlp.h: one autograd operator over BLAS
  // GEMMs and fused bias + GELU passes) instead of LibTorch's per-operator graph, the
  // reference. The two agree within float tolerance, not bit for bit. Only a plain MLP (no
  // LayerNorm, no dropout) can be fused: set_fused(true) on another is a pace::Error.
  void set_fused(bool fused);
  bool fused() const { return fused_; }
  bool plain() const { return plain_; }
  // Every Linear's weight [out, in] and bias [out], in order.
  std::vector<torch::Tensor> weights() const;
  std::vector<torch::Tensor> biases() const;
  // Zeroes the output layer, so the MLP starts as the constant 0: a residual branch added
  // this way begins as the identity of what it corrects.
  void zero_init_output();
  int64_t in_dim() const { return in_dim_; }
  int64_t out_dim() const { return out_dim_; }

  // The network in three parts, for a caller that assembles the first layer's pre-activation
  // from parts computed at different rates and mixes rows before the last, affine layer (the
  // policy's sampler: the observation's share once per call, the guidance branches combined
  // in the last hidden layer). With no hidden layers the first Linear is also the last, and
  // has_hidden_layers() is false.
  torch::nn::Linear first_linear() const;
  torch::nn::Linear last_linear() const;
  bool has_hidden_layers() const { return layers_->size() > 1; }
  // Every layer after the first Linear and before the last: the last hidden activation.
  torch::Tensor hidden_after_first_linear(torch::Tensor pre_activation);

 private:
  int64_t in_dim_;
  int64_t out_dim_;
  bool plain_ = true;
  bool fused_ = false;
  std::vector<torch::nn::Linear> linears_;
  torch::nn::Sequential layers_{nullptr};
};
TORCH_MODULE(Mlp);

// Sinusoidal embedding of scalar positions (Transformer positional encoding, also the flow
// policy's time embedding): [N] float -> [N, dim], half sines, half cosines, frequencies
// geometric from 1 to 1/max_period. dim must be even.
torch::Tensor sinusoidal_embedding(const torch::Tensor& positions, int64_t dim, double max_period = 10000.0);

}  // namespace pace::nn

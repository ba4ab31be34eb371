#pragma once
// Frame encoder over an ObservationLayout (the critic's E_v, reusable by the policy):
//   vector keys (`state`, `proprio`, others) -> standardise -> MLP,
//   `features` (embeddings computed elsewhere, e.g. SigLIP) -> standardise -> Linear projection,
//   `*_rgb` images, uint8 [N,H,W,3] -> float in [0,1] -> small strided CNN -> Linear,
//   the instruction -> hashed word ids (observation_layout.h) -> learned Embedding, mean-pooled,
// concatenated and projected to out_dim with a LayerNorm. The paper's backbone is SigLIP +
// Gemma; on a 2-core CPU this is cut to a few thousand parameters per key, and `features`
// is the door for real pretrained embeddings computed elsewhere.
#include <torch/torch.h>

#include <map>
#include <string>

#include "nn/encoder_config.h"
#include "nn/mlp.h"
#include "nn/mlp_kernel.h"
#include "nn/observation_layout.h"

namespace pace::nn {

struct ObservationEncoderOptions {
  ObservationLayout layout;
  int64_t out_dim = 64;            // f_t dimension
  int64_t vector_hidden = 64;      // hidden width of the MLP over state-like keys
  int64_t key_embed = 64;          // per-key embedding before the joint projection
  int64_t image_channels = 32;     // widest CNN layer
  int64_t instruction_vocab = 1024;
  int64_t instruction_dim = 16;
  int64_t max_words = 16;
};
// The options of an encoder with `config`'s widths over `layout`, projecting to `out_dim`.
ObservationEncoderOptions encoder_options(const EncoderConfig& config, const ObservationLayout& layout,
                                          int64_t out_dim);

// One batch of N frames: obs[key] is [N, D] float32 for vector keys, [N, H, W, 3] uint8 for
// images; instruction_words is [N, max_words] int64 (0 = padding), defined iff the layout
// reads the instruction.
struct ObsBatch {
  std::map<std::string, torch::Tensor> obs;
  torch::Tensor instruction_words;
  int64_t size() const;
};

// What the graph-free training pass keeps for its backward (ObservationEncoderImpl::
// forward_graph_free), one per thread and reused step after step: row-major float buffers.
struct EncoderTape {
  int64_t rows = 0;
  std::vector<float> features;                          // f(o) [rows, out_dim], the pass's output
  std::vector<std::vector<float>> inputs;               // per vector key, its standardised input
  std::vector<MlpTape> branches;                        // per vector key, its MLP's (or Linear's) pass
  std::vector<float> joint;                             // the projection's input [rows, joint]
  std::vector<float> x_hat, rstd;                       // LayerNorm's normalised input and 1 / std
  torch::Tensor ids;                                    // the instruction's words [rows, L]
  std::vector<float> grad_joint, grad_block;            // the backward's
};

class ObservationEncoderImpl : public torch::nn::Module {
 public:
  explicit ObservationEncoderImpl(ObservationEncoderOptions options);
  torch::Tensor forward(const ObsBatch& batch);  // [N, out_dim]
  // Sets the standardisation of vector keys from training frames ([N, D] per key); stored in
  // buffers so a checkpoint carries it. Each scale is at least 1e-2 observation units, so a
  // (near-)constant dimension cannot turn a small deviation at inference into a huge input.
  void fit_normalization(const std::map<std::string, torch::Tensor>& frames);
  const ObservationEncoderOptions& options() const { return options_; }
  // Runs the MLPs over state-like keys as nn::fused_mlp (MlpImpl::set_fused) and looks the
  // instruction's words up with nn::gather_rows instead of Embedding's operator (the same
  // values; the gradient summed in another order); the rest of the encoder stays LibTorch's.
  void set_fused_mlps(bool fused);

  // The training pass without an autograd graph (the policy's graph-free step,
  // policy/graph_free_objective.h): forward() on the fused path within float tolerance (the
  // projection's bias added after its product, LayerNorm's statistics in double), on
  // nn/mlp_kernel.h's passes, a BLAS GEMM for the projection and nn/layer_norm_kernel.h.
  // Writes tape.features; for_backward keeps the GELUs' derivatives for backward_graph_free.
  // Only where supports_graph_free(): no image key, every MLP plain.
  bool supports_graph_free() const;
  void forward_graph_free(const ObsBatch& batch, bool for_backward, EncoderTape& tape);
  // From d loss / d f(o), grad_features [rows, out_dim]: writes the gradient of every parameter
  // of the encoder (not added to what was there).
  void backward_graph_free(EncoderTape& tape, const float* grad_features);

 private:
  // The Linear layers of a vector key's branch (an MLP's, or the `features` projection).
  void key_layers(const std::string& key, std::vector<torch::Tensor>& weights, std::vector<torch::Tensor>& biases);
  static std::string module_name(const std::string& key);
  ObservationEncoderOptions options_;
  std::map<std::string, torch::nn::AnyModule> branches_;  // by obs key
  std::vector<Mlp> mlps_;                                 // the branches that are MLPs
  bool fused_ = false;                                    // set_fused_mlps
  std::map<std::string, torch::Tensor> mean_, inv_std_;  // buffers, vector keys only
  torch::nn::Embedding instruction_{nullptr};
  torch::nn::Linear project_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
};
TORCH_MODULE(ObservationEncoder);

// The small CNN for one image key: three stride-2 convolutions and global average pooling,
// enough to localise a few blocks at 64-128 px on a CPU.
class ImageEncoderImpl : public torch::nn::Module {
 public:
  ImageEncoderImpl(int64_t channels, int64_t out_dim);
  torch::Tensor forward(torch::Tensor images_u8);  // [N,H,W,3] uint8 -> [N,out_dim]

 private:
  torch::nn::Sequential convs_{nullptr};
  torch::nn::Linear head_{nullptr};
};
TORCH_MODULE(ImageEncoder);

}  // namespace pace::nn

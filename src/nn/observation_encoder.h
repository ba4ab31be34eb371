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

 private:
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

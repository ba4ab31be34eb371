#include "nn/observation_encoder.h"

#include "core/error.h"
#include "nn/mean_word_embedding.h"

namespace pace::nn {

namespace {
// Floor of the per-dimension observation scale, in observation units (metres, radians,
// quaternion components). A dimension the demonstrations hold almost still (the hand's
// quaternion x/y/z under an expert that keeps it upright: std ~1e-6) got scale 1 / std, so
// the ~1e-3 orientation drift of a closed-loop rollout became a z-score of hundreds and the
// policy's actions collapsed after the first replan. At the floor the same drift is ~0.1,
// while everything a task moves (positions, fingers, drawers, knobs) varies well above it.
constexpr double kObsStdFloor = 1e-2;
}  // namespace

int64_t ObsBatch::size() const {
  if (!obs.empty()) return obs.begin()->second.size(0);
  if (instruction_words.defined()) return instruction_words.size(0);
  return 0;
}

ImageEncoderImpl::ImageEncoderImpl(int64_t channels, int64_t out_dim) {
  const int64_t c1 = std::max<int64_t>(channels / 2, 4);
  convs_ = register_module(
      "convs", torch::nn::Sequential(
                   torch::nn::Conv2d(torch::nn::Conv2dOptions(3, c1, 5).stride(2).padding(2)), torch::nn::GELU(),
                   torch::nn::Conv2d(torch::nn::Conv2dOptions(c1, channels, 3).stride(2).padding(1)), torch::nn::GELU(),
                   torch::nn::Conv2d(torch::nn::Conv2dOptions(channels, channels, 3).stride(2).padding(1)),
                   torch::nn::GELU(), torch::nn::AdaptiveAvgPool2d(torch::nn::AdaptiveAvgPool2dOptions({1, 1}))));
  head_ = register_module("head", torch::nn::Linear(channels, out_dim));
}

torch::Tensor ImageEncoderImpl::forward(torch::Tensor images_u8) {
  // HWC uint8 as stored -> NCHW float in [0,1].
  torch::Tensor x = images_u8.permute({0, 3, 1, 2}).to(torch::kFloat32).div(255.0);
  return head_->forward(convs_->forward(x).flatten(1));
}

std::string ObservationEncoderImpl::module_name(const std::string& key) {
  std::string name = "obs_";
  for (char c : key) name.push_back(std::isalnum(static_cast<unsigned char>(c)) ? c : '_');
  return name;
}

ObservationEncoderOptions encoder_options(const EncoderConfig& config, const ObservationLayout& layout,
                                          int64_t out_dim) {
  ObservationEncoderOptions o;
  o.layout = layout;
  o.out_dim = out_dim;
  o.vector_hidden = config.vector_hidden;
  o.key_embed = config.key_embed;
  o.image_channels = config.image_channels;
  o.instruction_vocab = config.instruction_vocab;
  o.instruction_dim = config.instruction_dim;
  o.max_words = config.max_words;
  return o;
}

ObservationEncoderImpl::ObservationEncoderImpl(ObservationEncoderOptions options) : options_(std::move(options)) {
  int64_t joint = 0;
  for (const auto& k : options_.layout.keys) {
    const std::string name = module_name(k.key);
    if (k.is_image) {
      branches_[k.key] =
          torch::nn::AnyModule(register_module(name, ImageEncoder(options_.image_channels, options_.key_embed)));
    } else {
      const int64_t dim = k.shape.at(0);
      mean_[k.key] = register_buffer(name + "_mean", torch::zeros({dim}));
      inv_std_[k.key] = register_buffer(name + "_inv_std", torch::ones({dim}));
      if (k.key == "features") {
        branches_[k.key] = torch::nn::AnyModule(register_module(name, torch::nn::Linear(dim, options_.key_embed)));
      } else {
        mlps_.push_back(
            register_module(name, Mlp(dim, std::vector<int64_t>{options_.vector_hidden}, options_.key_embed)));
        branches_[k.key] = torch::nn::AnyModule(mlps_.back());
      }
    }
    joint += options_.key_embed;
  }
  if (options_.layout.instruction) {
    // Row 0 is the padding word: it stays zero and gets no gradient.
    instruction_ = register_module(
        "instruction",
        torch::nn::Embedding(
            torch::nn::EmbeddingOptions(options_.instruction_vocab + 1, options_.instruction_dim).padding_idx(0)));
    joint += options_.instruction_dim;
  }
  if (joint == 0) throw Error("observation encoder has no inputs");
  project_ = register_module("project", torch::nn::Linear(joint, options_.out_dim));
  norm_ = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({options_.out_dim})));
}

void ObservationEncoderImpl::set_fused_mlps(bool fused) {
  fused_ = fused;
  for (auto& mlp : mlps_) mlp->set_fused(fused);
}

void ObservationEncoderImpl::fit_normalization(const std::map<std::string, torch::Tensor>& frames) {
  torch::NoGradGuard no_grad;
  for (auto& [key, mean] : mean_) {
    auto it = frames.find(key);
    if (it == frames.end()) throw Error("no frames to fit the normalisation of this key", {"", "", "obs/" + key});
    torch::Tensor x = it->second.to(torch::kFloat32);
    torch::Tensor m = x.mean(0);
    torch::Tensor s = x.size(0) > 1 ? x.std(0) : torch::ones_like(m);
    s = torch::clamp_min(s, kObsStdFloor);
    mean.copy_(m);
    inv_std_.at(key).copy_(1.0 / s);
  }
}

torch::Tensor ObservationEncoderImpl::forward(const ObsBatch& batch) {
  std::vector<torch::Tensor> parts;
  for (const auto& k : options_.layout.keys) {
    auto it = batch.obs.find(k.key);
    if (it == batch.obs.end()) throw Error("batch lacks an observation key of the layout", {"", "", "obs/" + k.key});
    torch::Tensor x = it->second;
    if (!k.is_image) x = (x - mean_.at(k.key)) * inv_std_.at(k.key);
    parts.push_back(branches_.at(k.key).forward(x));
  }
  if (options_.layout.instruction) {
    torch::Tensor ids = batch.instruction_words;
    if (!ids.defined()) throw Error("batch lacks the instruction words the layout reads", {"", "", "instruction"});
    if (fused_) {
      // The same mean as one operator over the present words (nn/mean_word_embedding.h).
      parts.push_back(mean_word_embedding(instruction_->weight, ids));
    } else {
      torch::Tensor present = (ids > 0).to(torch::kFloat32).unsqueeze(2);  // [N, L, 1]
      // The padding row's gradient is 0: every padding word is multiplied by present = 0.
      torch::Tensor words = instruction_->forward(ids);
      torch::Tensor summed = (words * present).sum(1);
      parts.push_back(summed / present.sum(1).clamp_min(1.0));  // mean over the words present
    }
  }
  return norm_->forward(project_->forward(torch::cat(parts, 1)));
}

}  // namespace pace::nn

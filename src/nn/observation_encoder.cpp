#include "nn/observation_encoder.h"

#include "core/error.h"
#include "nn/fused_mlp.h"
#include "nn/layer_norm_kernel.h"
#include "nn/mean_word_embedding.h"
#include "nn/mlp_kernel.h"
#include "nn/train_step.h"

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

bool ObservationEncoderImpl::supports_graph_free() const {
  for (const auto& k : options_.layout.keys)
    if (k.is_image) return false;
  for (const auto& mlp : mlps_)
    if (!mlp->plain()) return false;
  return true;
}

void ObservationEncoderImpl::key_layers(const std::string& key, std::vector<torch::Tensor>& weights,
                                        std::vector<torch::Tensor>& biases) {
  if (key == "features") {
    const auto& linear = branches_.at(key).get<torch::nn::Linear>();
    weights = {linear->weight};
    biases = {linear->bias};
  } else {
    const auto& mlp = branches_.at(key).get<Mlp>();
    weights = mlp->weights();
    biases = mlp->biases();
  }
}

void ObservationEncoderImpl::forward_graph_free(const ObsBatch& batch, bool for_backward, EncoderTape& tape) {
  if (!supports_graph_free()) throw Error("the graph-free encoder pass needs a layout without images and plain MLPs");
  const int64_t N = batch.size(), E = options_.key_embed, F = options_.out_dim;
  const int64_t J = project_->weight.size(1);
  tape.rows = N;
  tape.joint.resize(static_cast<size_t>(N * J));
  const size_t keys = options_.layout.keys.size();
  tape.inputs.resize(keys);
  tape.branches.resize(keys);
  std::vector<float> out(static_cast<size_t>(N * E));
  std::vector<torch::Tensor> weights, biases;
  int64_t column = 0;
  for (size_t i = 0; i < keys; ++i) {
    const auto& k = options_.layout.keys[i];
    auto it = batch.obs.find(k.key);
    if (it == batch.obs.end()) throw Error("batch lacks an observation key of the layout", {"", "", "obs/" + k.key});
    const torch::Tensor x = it->second.to(torch::kFloat32).contiguous();
    const int64_t D = mean_.at(k.key).numel();
    if (x.dim() != 2 || x.size(0) != N || x.size(1) != D)
      throw Error("batch's observation is not [" + std::to_string(N) + ", " + std::to_string(D) + "]",
                  {"", "", "obs/" + k.key});
    // (x - mean) * inv_std, forward()'s two float operations per element.
    std::vector<float>& xs = tape.inputs[i];
    xs.resize(static_cast<size_t>(N * D));
    const float *px = x.data_ptr<float>(), *mean = mean_.at(k.key).data_ptr<float>(),
                *inv = inv_std_.at(k.key).data_ptr<float>();
    for (int64_t n = 0; n < N; ++n)
      for (int64_t d = 0; d < D; ++d) xs[static_cast<size_t>(n * D + d)] = (px[n * D + d] - mean[d]) * inv[d];
    key_layers(k.key, weights, biases);
    tape.branches[i].forward(xs.data(), N, dense_layers(weights, biases), for_backward, out.data());
    for (int64_t n = 0; n < N; ++n)
      std::copy(out.data() + n * E, out.data() + (n + 1) * E, tape.joint.data() + n * J + column);
    column += E;
  }
  if (options_.layout.instruction) {
    if (!batch.instruction_words.defined())
      throw Error("batch lacks the instruction words the layout reads", {"", "", "instruction"});
    tape.ids = batch.instruction_words.to(torch::kInt64).contiguous();
    if (tape.ids.dim() != 2 || tape.ids.size(0) != N)
      throw Error("batch's instruction words are not [" + std::to_string(N) + ", words]", {"", "", "instruction"});
    const torch::Tensor& table = instruction_->weight;
    mean_word_embedding_forward(table.data_ptr<float>(), table.size(0), table.size(1), tape.ids.data_ptr<int64_t>(), N,
                                tape.ids.size(1), tape.joint.data() + column, J);
  }
  // The projection, then LayerNorm (into f(o)).
  std::vector<float> pre(static_cast<size_t>(N * F));
  sgemm(false, true, N, F, J, 1.0f, tape.joint.data(), J, project_->weight.data_ptr<float>(), J, 0.0f, pre.data(), F);
  add_bias(pre.data(), N, F, F, project_->bias.data_ptr<float>());
  tape.features.resize(static_cast<size_t>(N * F));
  tape.x_hat.resize(static_cast<size_t>(N * F));
  tape.rstd.resize(static_cast<size_t>(N));
  layer_norm_forward(pre.data(), N, F, norm_->weight.data_ptr<float>(), norm_->bias.data_ptr<float>(),
                     static_cast<float>(norm_->options.eps()), tape.features.data(), tape.x_hat.data(),
                     tape.rstd.data());
}

void ObservationEncoderImpl::backward_graph_free(EncoderTape& tape, const float* grad_features) {
  const int64_t N = tape.rows, E = options_.key_embed, F = options_.out_dim;
  const int64_t J = project_->weight.size(1);
  // LayerNorm, then the projection: d joint = d pre W.
  std::vector<float> grad_pre(static_cast<size_t>(N * F));
  layer_norm_backward(grad_features, tape.x_hat.data(), tape.rstd.data(), norm_->weight.data_ptr<float>(), N, F,
                      grad_pre.data(), gradient_to_write(norm_->weight), gradient_to_write(norm_->bias));
  sgemm(true, false, F, J, N, 1.0f, grad_pre.data(), F, tape.joint.data(), J, 0.0f, gradient_to_write(project_->weight),
        J);
  column_sums(grad_pre.data(), N, F, gradient_to_write(project_->bias));
  tape.grad_joint.resize(static_cast<size_t>(N * J));
  sgemm(false, false, N, J, F, 1.0f, grad_pre.data(), F, project_->weight.data_ptr<float>(), J, 0.0f,
        tape.grad_joint.data(), J);
  // Each key's branch from its columns of d joint; no gradient for its input (data).
  std::vector<torch::Tensor> weights, biases;
  tape.grad_block.resize(static_cast<size_t>(N * E));
  int64_t column = 0;
  for (size_t i = 0; i < options_.layout.keys.size(); ++i) {
    key_layers(options_.layout.keys[i].key, weights, biases);
    const std::vector<DenseLayer> layers = dense_layers(weights, biases);
    for (int64_t n = 0; n < N; ++n)
      std::copy(tape.grad_joint.data() + n * J + column, tape.grad_joint.data() + n * J + column + E,
                tape.grad_block.data() + n * E);
    std::vector<float*> grad_w, grad_b;
    for (size_t l = 0; l < layers.size(); ++l) {
      grad_w.push_back(gradient_to_write(weights[l]));
      grad_b.push_back(gradient_to_write(biases[l]));
    }
    tape.branches[i].backward(tape.inputs[i].data(), N, layers, tape.grad_block.data(), {}, grad_w, grad_b);
    column += E;
  }
  if (options_.layout.instruction) {
    const torch::Tensor& table = instruction_->weight;
    float* grad_table = gradient_to_write(table);
    std::fill(grad_table, grad_table + table.numel(), 0.0f);
    mean_word_embedding_add_gradient(tape.grad_joint.data() + column, J, tape.ids.data_ptr<int64_t>(), N,
                                     tape.ids.size(1), table.size(1), grad_table);
  }
}

}  // namespace pace::nn

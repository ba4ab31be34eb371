#include "nn/visual_features.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <atomic>
#include <chrono>
#include <exception>
#include <nlohmann/json.hpp>

#include "core/rng.h"
#include "data/episode_store.h"
#include "nn/checkpoint.h"
#include "nn/data_parallel_shards.h"
#include "nn/torch_runtime.h"

namespace pace::nn {

namespace {

constexpr const char* kCheckpointKind = "pace_visual_features";
constexpr int kCheckpointVersion = 1;

}  // namespace

// Outside the anonymous namespace: VisualFeatureEncoder::Impl (declared in the header) holds one,
// and a unity batch, which includes this file, would warn about a member of internal linkage.
namespace visual_features_detail {

// Convolutional autoencoder over [N, 3, S, S] frames in [0,1]: three stride-2 convolutions to
// an (S/8)^2 grid, a linear bottleneck of feature_dim (the stored features), and the mirror
// image of transposed convolutions back to pixels. The bottleneck keeps the grid's layout
// (no global pooling), so where things are in the frame survives into the features.
class AutoencoderImpl : public torch::nn::Module {
 public:
  AutoencoderImpl(int64_t image_size, int64_t channels, int64_t feature_dim)
      : grid_(image_size / 8), channels_(channels) {
    const int64_t c1 = std::max<int64_t>(channels / 2, 1);
    namespace nn = torch::nn;
    encoder_ = register_module(
        "encoder",
        nn::Sequential(nn::Conv2d(nn::Conv2dOptions(3, c1, 5).stride(2).padding(2)), nn::GELU(),
                       nn::Conv2d(nn::Conv2dOptions(c1, channels, 3).stride(2).padding(1)), nn::GELU(),
                       nn::Conv2d(nn::Conv2dOptions(channels, channels, 3).stride(2).padding(1)), nn::GELU()));
    bottleneck_ = register_module("bottleneck", nn::Linear(channels * grid_ * grid_, feature_dim));
    expand_ = register_module("expand", nn::Linear(feature_dim, channels * grid_ * grid_));
    decoder_ = register_module(
        "decoder",
        nn::Sequential(
            nn::GELU(), nn::ConvTranspose2d(nn::ConvTranspose2dOptions(channels, channels, 4).stride(2).padding(1)),
            nn::GELU(), nn::ConvTranspose2d(nn::ConvTranspose2dOptions(channels, c1, 4).stride(2).padding(1)),
            nn::GELU(), nn::ConvTranspose2d(nn::ConvTranspose2dOptions(c1, 3, 4).stride(2).padding(1))));
  }

  static torch::Tensor to_float(const torch::Tensor& frames_u8) {
    return frames_u8.permute({0, 3, 1, 2}).to(torch::kFloat32).div(255.0);  // HWC uint8 -> NCHW [0,1]
  }
  torch::Tensor encode(const torch::Tensor& x) { return bottleneck_->forward(encoder_->forward(x).flatten(1)); }
  torch::Tensor decode(const torch::Tensor& z) {
    torch::Tensor g = expand_->forward(z).view({z.size(0), channels_, grid_, grid_});
    return torch::sigmoid(decoder_->forward(g));
  }

 private:
  int64_t grid_, channels_;
  torch::nn::Sequential encoder_{nullptr}, decoder_{nullptr};
  torch::nn::Linear bottleneck_{nullptr}, expand_{nullptr};
};
TORCH_MODULE(Autoencoder);

}  // namespace visual_features_detail

using visual_features_detail::Autoencoder;
using visual_features_detail::AutoencoderImpl;

namespace {

void check_image_size(int64_t size, const ErrorContext& where) {
  if (size < 8 || size > 128 || size % 8 != 0)
    throw Error("image size " + std::to_string(size) + " is not a multiple of 8 in 8..128", where);
}

// Every `stride`-th frame of the image key of every episode, in store and episode order,
// split into training frames and held-out frames (every 10th episode).
struct Frames {
  std::vector<uint8_t> train, held_out;
  int64_t size = 0;
};

void append_frames(const NdArray<uint8_t>& images, int stride, std::vector<uint8_t>& out) {
  const int64_t row = images.row_size();
  for (int64_t t = 0; t < images.rows(); t += stride) out.insert(out.end(), images.row(t), images.row(t) + row);
}

Frames read_frames(const std::vector<std::string>& stores, const VisualFeatureConfig& config) {
  Frames f;
  int64_t episode_index = 0;
  for (const std::string& path : stores) {
    EpisodeReader reader(path);
    ReadOptions options;
    options.only_obs_keys = {config.image_key};
    for (const auto& info : reader.episodes()) {
      Episode e = reader.read(info.name, options);
      auto it = e.image_obs.find(config.image_key);
      if (it == e.image_obs.end())
        throw Error("no image observation '" + config.image_key + "' to train the visual encoder on",
                    {path, info.name, "obs/" + config.image_key});
      const auto& shape = it->second.shape;
      if (f.size == 0) {
        check_image_size(shape[1], {path, info.name, "obs/" + config.image_key});
        f.size = shape[1];
      }
      if (shape[1] != f.size || shape[2] != f.size)
        throw Error("image size " + shape_to_string({shape[1], shape[2]}) + " differs from the first episode's " +
                        std::to_string(f.size),
                    {path, info.name, "obs/" + config.image_key});
      append_frames(it->second, config.frame_stride, episode_index % 10 == 9 ? f.held_out : f.train);
      ++episode_index;
    }
  }
  if (f.train.empty())
    throw Error("no frames to train the visual encoder on", {stores.empty() ? "" : stores[0], "", ""});
  return f;
}

torch::Tensor as_tensor(std::vector<uint8_t>& bytes, int64_t size) {
  const int64_t n = static_cast<int64_t>(bytes.size()) / (size * size * 3);
  return torch::from_blob(bytes.data(), {n, size, size, 3}, torch::kUInt8);
}

double mean_reconstruction_loss(Autoencoder& model, const torch::Tensor& frames) {
  torch::NoGradGuard no_grad;
  double total = 0.0;
  const int64_t n = frames.size(0), chunk = 256;
  for (int64_t i = 0; i < n; i += chunk) {
    torch::Tensor x = AutoencoderImpl::to_float(frames.slice(0, i, std::min(n, i + chunk)));
    total += torch::mse_loss(model->decode(model->encode(x)), x, torch::Reduction::Sum).item<double>();
  }
  return total / (static_cast<double>(n) * frames[0].numel());
}

}  // namespace

void VisualFeatureConfig::overlay(ConfigSection& section) {
  config_fields::TomlOverlay overlay(section);
  fields(overlay);
}

struct VisualFeatureEncoder::Impl {
  VisualFeatureConfig config;
  int64_t image_size = 0;
  Autoencoder model{nullptr};
};

VisualFeatureEncoder VisualFeatureEncoder::train(const std::vector<std::string>& stores,
                                                 const VisualFeatureConfig& config, bool progress,
                                                 VisualFeatureTrainSummary* summary) {
  const auto start = std::chrono::steady_clock::now();
  set_torch_threads(config.threads);
  Frames frames = read_frames(stores, config);
  torch::Tensor train = as_tensor(frames.train, frames.size);
  torch::manual_seed(static_cast<uint64_t>(config.seed));
  auto impl = std::make_shared<Impl>();
  impl->config = config;
  impl->image_size = frames.size;
  impl->model = Autoencoder(frames.size, config.channels, config.feature_dim);
  impl->model->train();
  torch::optim::Adam optimizer(impl->model->parameters(), torch::optim::AdamOptions(config.lr));
  Rng rng(static_cast<uint64_t>(config.seed) ^ 0x5eedf00dULL);
  const int64_t n = train.size(0);
  ProgressBar bar("visual encoder", config.steps, progress);
  double first = 0.0, tail = 0.0;
  int64_t tail_count = 0;
  std::vector<int64_t> index(static_cast<size_t>(std::min<int64_t>(config.batch_size, n)));
  // threads > 1: in-process shards of every batch (nn/data_parallel_shards.h); LibTorch's
  // intra-op threads synchronise at every convolution and made 2 threads 4x slower than 1.
  std::unique_ptr<ShardThreads> shard_threads;
  std::unique_ptr<ShardReplicas<Autoencoder>> replicas;
  if (config.threads > 1) {
    shard_threads = std::make_unique<ShardThreads>(config.threads);
    replicas = std::make_unique<ShardReplicas<Autoencoder>>(
        impl->model, config.threads, [&] { return Autoencoder(frames.size, config.channels, config.feature_dim); });
  }
  for (int step = 0; step < config.steps; ++step) {
    for (auto& i : index) i = rng.integer(0, n - 1);
    torch::Tensor x = AutoencoderImpl::to_float(train.index_select(0, torch::tensor(index, torch::kInt64)));
    double value = 0.0;
    if (!replicas) {
      optimizer.zero_grad();
      torch::Tensor loss = torch::mse_loss(impl->model->decode(impl->model->encode(x)), x);
      loss.backward();
      value = loss.item<double>();
    } else {
      const int shards = shard_threads->shards();
      const double pixels = static_cast<double>(x.numel());  // each shard: its share of the batch mean
      std::vector<double> parts(static_cast<size_t>(shards), 0.0);
      replicas->run_shards(*shard_threads, [&](int s) {
        const auto [begin, end] = shard_bounds(x.size(0), s, shards);
        if (begin == end) return;
        const torch::Tensor xs = x.slice(0, begin, end);
        Autoencoder& model = replicas->module(s);
        torch::Tensor loss = (model->decode(model->encode(xs)) - xs).pow(2).sum() / pixels;
        loss.backward();
        parts[static_cast<size_t>(s)] = loss.item<double>();
      });
      for (double p : parts) value += p;
    }
    optimizer.step();
    if (!std::isfinite(value)) throw Error("the visual encoder's loss is not finite at step " + std::to_string(step));
    if (step == 0) first = value;
    if (step >= config.steps - 100) {
      tail += value;
      ++tail_count;
    }
    bar.advance();
    if (step % 50 == 0) bar.set_postfix("mse " + std::to_string(value).substr(0, 7));
  }
  bar.finish();
  impl->model->eval();
  if (summary) {
    summary->frames = n;
    summary->image_size = frames.size;
    summary->first_loss = first;
    summary->final_loss = tail / std::max<int64_t>(1, tail_count);
    summary->held_out_loss = frames.held_out.empty()
                                 ? std::numeric_limits<double>::quiet_NaN()
                                 : mean_reconstruction_loss(impl->model, as_tensor(frames.held_out, frames.size));
    summary->seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  VisualFeatureEncoder out;
  out.impl_ = impl;
  return out;
}

void VisualFeatureEncoder::save(const std::string& path) const {
  nlohmann::json j;
  j["kind"] = kCheckpointKind;
  j["version"] = kCheckpointVersion;
  j["image_size"] = impl_->image_size;
  j["config"] = config_fields::fields_to_json(impl_->config);
  save_checkpoint(path, *impl_->model, j.dump());
}

VisualFeatureEncoder VisualFeatureEncoder::load(const std::string& path) {
  const std::string text = read_checkpoint_config(path);
  auto impl = std::make_shared<Impl>();
  try {
    auto j = nlohmann::json::parse(text);
    if (j.value("kind", "") != kCheckpointKind)
      throw Error("not a visual feature encoder checkpoint (kind '" + j.value("kind", "") + "')", {path, "", "kind"});
    if (j.at("version").get<int>() != kCheckpointVersion)
      throw Error("unsupported visual encoder checkpoint version", {path, "", "version"});
    config_fields::fields_from_json(impl->config, j.at("config"));
    impl->image_size = j.at("image_size").get<int64_t>();
    check_image_size(impl->image_size, {path, "", "image_size"});
    if (impl->config.feature_dim <= 0 || impl->config.channels < 2)
      throw Error("invalid encoder widths", {path, "", "config"});
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(std::string("invalid visual encoder checkpoint configuration: ") + e.what(), {path, "", "pace_config"});
  }
  impl->model = Autoencoder(impl->image_size, impl->config.channels, impl->config.feature_dim);
  load_checkpoint_weights(path, *impl->model);
  impl->model->eval();
  VisualFeatureEncoder out;
  out.impl_ = impl;
  return out;
}

const VisualFeatureConfig& VisualFeatureEncoder::config() const { return impl_->config; }
int64_t VisualFeatureEncoder::image_size() const { return impl_->image_size; }

NdArray<float> VisualFeatureEncoder::encode(const NdArray<uint8_t>& frames, const ErrorContext& where) const {
  const auto& s = frames.shape;
  if (s.size() != 4 || s[1] != impl_->image_size || s[2] != impl_->image_size || s[3] != 3) {
    throw Error("frames of shape " + shape_to_string(s) + " do not fit the visual encoder (trained on [T," +
                    std::to_string(impl_->image_size) + "," + std::to_string(impl_->image_size) + ",3])",
                where);
  }
  torch::NoGradGuard no_grad;
  // Chunks of a fixed size, whole forward passes run concurrently on LibTorch's threads (as
  // critic labelling does): one synchronisation per call, and the same bits at any thread count.
  const int64_t n = s[0], dim = impl_->config.feature_dim, chunk = 64;
  NdArray<float> out({n, dim});
  auto* data = const_cast<uint8_t*>(frames.values.data());  // from_blob wants non-const; only read
  torch::Tensor all = torch::from_blob(data, {n, s[1], s[2], 3}, torch::kUInt8);
  const int64_t chunks = (n + chunk - 1) / chunk;
  std::atomic<int64_t> next{0};
  std::vector<std::exception_ptr> errors(static_cast<size_t>(std::max(1, at::get_num_threads())));
  at::parallel_for(0, static_cast<int64_t>(errors.size()), 1, [&](int64_t first, int64_t last) {
    for (int64_t worker = first; worker < last; ++worker) {
      try {
        torch::NoGradGuard worker_no_grad;  // grad mode is per thread
        for (int64_t c = next++; c < chunks; c = next++) {
          const int64_t i = c * chunk, end = std::min(n, i + chunk);
          torch::Tensor z = impl_->model->encode(AutoencoderImpl::to_float(all.slice(0, i, end))).contiguous();
          std::copy(z.data_ptr<float>(), z.data_ptr<float>() + (end - i) * dim, out.values.begin() + i * dim);
        }
      } catch (...) {
        errors[static_cast<size_t>(worker)] = std::current_exception();
        next = chunks;
      }
    }
  });
  for (const auto& e : errors)
    if (e) std::rethrow_exception(e);
  return out;
}

FeatureStoreSummary add_visual_features(const VisualFeatureEncoder& encoder, const std::string& in,
                                        const std::string& out, bool keep_images, ProgressBar* progress) {
  set_torch_threads(encoder.config().threads);
  const std::string key = encoder.config().image_key;
  FeatureStoreSummary summary;
  EpisodeReader reader(in);
  EpisodeWriter writer = EpisodeWriter::create(out, reader.dataset_info().env_args);
  std::map<std::string, std::string> renamed;
  for (const auto& info : reader.episodes()) {
    Episode e = reader.read(info.name);
    auto it = e.image_obs.find(key);
    if (it == e.image_obs.end())
      throw Error("no image observation '" + key + "' to compute features from", {in, info.name, "obs/" + key});
    e.float_obs[kObsFeatures] = encoder.encode(it->second, {in, info.name, "obs/" + key});
    if (!keep_images) e.image_obs.clear();
    renamed[info.name] = writer.add(e);
    ++summary.episodes;
    summary.frames += e.length();
    if (progress) progress->advance();
  }
  for (const auto& [mask, names] : reader.dataset_info().masks) {
    std::vector<std::string> mapped;
    for (const auto& n : names)
      if (renamed.count(n)) mapped.push_back(renamed.at(n));
    writer.set_mask(mask, mapped);
  }
  writer.commit();  // atomic rename; the reader's open handle on `in` (if the same path) stays valid
  return summary;
}

}  // namespace pace::nn

// Image observations: the two CNNs that read camera frames, at 64x64 and 128x128 and at 1 and 2
// threads (args: image size, threads). Counters: frames_per_s and items_per_second (the same
// figure: frames).
//   BM_FeatureEncoderTrain: the frozen feature encoder's autoencoder (nn/visual_features.h,
//     `pace encoder train`), `[features]` defaults (batch 32, 16 channels, 32 features), frames
//     through one optimiser step; each iteration is one train() of kTrainSteps steps, reading a
//     small store written here (a few ms of the ~second it takes);
//   BM_FeatureEncoderEncode: its encode() (`pace data features`), frames per second;
//   BM_CriticImageTrain: GLC-Critic stage-1 steps reading `agentview_rgb` through the critic's
//     own trainable CNN (nn/observation_encoder.h ImageEncoder), centres per second: the
//     end-to-end image critic the loop does not use (issue 10: 818 s) because of this cost;
//   BM_CriticImageLabel: Critic::predict of that critic over whole episodes, centres per second.
// Run: build/bench/nn/bench_visual_encoder --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <filesystem>
#include <map>

#include "core/log.h"
#include "critic/critic.h"
#include "critic/critic_frames.h"
#include "critic/critic_trainer.h"
#include "data/episode_store.h"
#include "nn/torch_runtime.h"
#include "nn/visual_features.h"
#include "support/synthetic_episode.h"

namespace {

using namespace pace;

constexpr int kTrainSteps = 6;
constexpr int64_t kEncodeFrames = 256;

Dataset image_data(int64_t size, int64_t episodes, int64_t length) {
  Dataset d;
  for (int64_t i = 0; i < episodes; ++i) {
    Episode e = testing_support::make_episode(length, i, i % 3 != 0, size);
    e.info.name = "demo_" + std::to_string(i);
    d.episodes.push_back(std::move(e));
  }
  return d;
}

// One store per image size, written once per process: what `pace encoder train` reads.
const std::string& image_store(int64_t size) {
  static std::map<int64_t, std::string> paths;
  auto it = paths.find(size);
  if (it != paths.end()) return it->second;
  const auto dir = testing_support::scratch_dir("bench_visual_encoder");
  const std::string path = (dir / ("frames_" + std::to_string(size) + ".h5")).string();
  EpisodeWriter writer = EpisodeWriter::create(path);
  for (const Episode& e : image_data(size, 4, 64).episodes) writer.add(e);
  writer.commit();
  return paths[size] = path;
}

nn::VisualFeatureConfig feature_config(int threads) {
  nn::VisualFeatureConfig c;  // configs/default.toml [features]
  c.channels = 16;
  c.feature_dim = 32;
  c.batch_size = 32;
  c.frame_stride = 1;
  c.threads = threads;
  return c;
}

void set_frame_counters(benchmark::State& state, int64_t frames) {
  state.SetItemsProcessed(frames);
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(frames), benchmark::Counter::kIsRate);
}

void BM_FeatureEncoderTrain(benchmark::State& state) {
  const int64_t size = state.range(0);
  const int threads = static_cast<int>(state.range(1));
  const std::string& store = image_store(size);
  nn::VisualFeatureConfig config = feature_config(threads);
  config.steps = kTrainSteps;
  nn::VisualFeatureEncoder::train({store}, config, false);  // warm-up: allocator, thread pool
  int64_t frames = 0;
  for (auto _ : state) {
    auto encoder = nn::VisualFeatureEncoder::train({store}, config, false);
    benchmark::DoNotOptimize(&encoder);
    frames += static_cast<int64_t>(config.steps) * config.batch_size;
  }
  set_frame_counters(state, frames);
}

void BM_FeatureEncoderEncode(benchmark::State& state) {
  const int64_t size = state.range(0);
  const int threads = static_cast<int>(state.range(1));
  nn::VisualFeatureConfig config = feature_config(threads);
  config.steps = 1;
  const auto encoder = nn::VisualFeatureEncoder::train({image_store(size)}, config, false);
  const Dataset data = image_data(size, 1, kEncodeFrames);
  const NdArray<uint8_t>& images = data.episodes[0].image_obs.at(kObsAgentviewRgb);
  set_torch_threads(threads);
  benchmark::DoNotOptimize(encoder.encode(images).values.data());
  int64_t frames = 0;
  for (auto _ : state) {
    auto features = encoder.encode(images);
    benchmark::DoNotOptimize(features.values.data());
    frames += kEncodeFrames;
  }
  set_frame_counters(state, frames);
}

CriticConfig image_critic_config(int threads) {
  CriticConfig c;
  c.encoder.obs_keys = {kObsAgentviewRgb};
  c.threads = threads;
  return c;
}

void BM_CriticImageTrain(benchmark::State& state) {
  const int64_t size = state.range(0);
  const int threads = static_cast<int>(state.range(1));
  set_torch_threads(threads);
  const Dataset data = image_data(size, 4, 96);
  const CriticConfig config = image_critic_config(threads);
  std::vector<const Episode*> episodes;
  std::vector<EpisodeInfo> infos;
  for (const auto& e : data.episodes) {
    episodes.push_back(&e);
    infos.push_back(e.info);
  }
  nn::ObservationLayout layout;
  layout.keys = {{kObsAgentviewRgb, {size, size, 3}, true}};
  const RemainingCostModel costs = RemainingCostModel::fit(infos, config.cost);
  torch::manual_seed(0);
  const std::vector<CriticTask> tasks{{0, 3, "a"}};
  GlcCritic model(config, layout, tasks);
  CriticFrames frames(episodes, layout, costs, {{0, 0}}, config);
  std::vector<int64_t> train;
  for (int64_t i = 0; i < frames.num_episodes(); ++i) train.push_back(i);
  CriticTrainer trainer(model, frames, train, {}, config);
  const auto batches = trainer.epoch_batches();
  size_t next = 0;
  int64_t processed = 0;
  for (auto _ : state) {
    CriticBatch b = frames.batch(batches[next], config.chunk_len, config.context_radius());
    next = (next + 1) % batches.size();
    benchmark::DoNotOptimize(trainer.stage1_step(b));
    processed += b.valid.sum().item<int64_t>();
  }
  set_frame_counters(state, processed);
}

void BM_CriticImageLabel(benchmark::State& state) {
  const int64_t size = state.range(0);
  const int threads = static_cast<int>(state.range(1));
  // 1,024 centres: two passes of 512 (eval_batch_frames), so two threads have one each.
  const Dataset data = image_data(size, 8, 128);
  CriticConfig config = image_critic_config(threads);
  config.stage1_epochs = 1;
  config.stage2_epochs = 1;
  const Critic critic = Critic::train({{"bench", data}}, config);
  set_torch_threads(threads);
  std::vector<const Episode*> episodes;
  for (const auto& e : data.episodes) episodes.push_back(&e);
  benchmark::DoNotOptimize(critic.predict(episodes).data());  // warm-up
  int64_t processed = 0;
  for (auto _ : state) {
    auto predictions = critic.predict(episodes);
    benchmark::DoNotOptimize(predictions.data());
    for (const Episode* e : episodes) processed += e->length();
  }
  set_frame_counters(state, processed);
}

void image_args(benchmark::internal::Benchmark* b) {
  for (int64_t size : {64, 128})
    for (int64_t threads : {1, 2}) b->Args({size, threads});
  b->ArgNames({"size", "threads"})->Unit(benchmark::kMillisecond)->UseRealTime();
}

BENCHMARK(BM_FeatureEncoderTrain)->Apply(image_args);
BENCHMARK(BM_FeatureEncoderEncode)->Apply(image_args);
BENCHMARK(BM_CriticImageTrain)->Apply(image_args);
BENCHMARK(BM_CriticImageLabel)->Apply(image_args);

}  // namespace

int main(int argc, char** argv) {
  set_log_level("warn");  // the label benchmark's Critic::train would log every epoch
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  std::filesystem::remove_all(testing_support::scratch_dir("bench_visual_encoder"));
  return 0;
}

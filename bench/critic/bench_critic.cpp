// GLC-Critic throughput at the default model size on state observations (a 32-D state and
// the instruction), 1 and 2 LibTorch threads:
//   BM_Sgemm: the machine's measured sgemm peak (512^3, through LibTorch's BLAS), GFLOP/s;
//   BM_CriticTrainStage1 / BM_CriticTrainStage2: frames per second through one optimiser step
//     (stage 1: every part of the model; stage 2: forward of all, backward of G_psi only); at
//     2 threads in-process shards (critic_trainer.h); stage 1's gemm_frac counts the TempEnc's
//     nominal FLOPs (below) three times (forward and a backward of two GEMMs per GEMM);
//   BM_CriticLabel: frames per second of Critic::predict over whole episodes (labelling), at
//     the default pass size (512 centres) and two others, and `gemm_frac`: the fraction of
//     the sgemm peak (measured in this run, at the same thread count) that the TempEnc's
//     nominal FLOPs at that rate make up. Nominal: every one of the 2r+1 window tokens through
//     every layer (2.38 MFLOP per centre at the default size), as issue 14 counts them; the
//     centre-only last layer does about 1.6x fewer, so gemm_frac can be read as "share of the
//     sgemm-bound rate of the full computation".
//   BM_CriticLabelFused: the same with CriticConfig::fused_kernels, the native labelling path
//     (GlcCriticImpl::forward_labelling, nn/temporal_encoder_kernel.h), at the default pass
//     size; gemm_frac counts the same nominal FLOPs (it computes fewer: its padding centres are
//     skipped and its last layer has no key and value GEMM), so that the two rates compare.
//   BM_LabelFloor: the TempEnc's share of a labelling pass (512 centres, 1 thread) that no
//     implementation of this model avoids, as frames per second: its GEMMs (the per-frame
//     first-layer projection, then for every window token the out-projection and feed-forward
//     of layer 1 and the keys and values of layer 2; the centre's rows of layer 2), the
//     attention (nn::window_attention: all tokens in layer 1, the centre's query in layer 2),
//     and one pass each of LibTorch's LayerNorm and GELU (oneDNN) over every [tokens, width]
//     they run on. The window layout's additions, the residuals, the encoder, the base critic
//     and the heads are left out, so a labelling pass is slower than this by construction.
//   BM_WindowAttention: the TempEnc's attention alone at a labelling pass's size, as LibTorch
//     operators (0, 2) and as nn::window_attention (1, 3), forward (0, 1) and forward and
//     backward (2, 3), windows per second.
// Run: build/bench/critic/bench_critic --benchmark_counters_tabular=true
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>

#include "core/rng.h"
#include "critic/critic.h"
#include "critic/critic_frames.h"
#include "critic/critic_trainer.h"
#include "nn/torch_runtime.h"
#include "nn/window_attention.h"
#include "support/sgemm_peak.h"
#include "targets/phase_progress.h"

namespace {

using namespace pace;

constexpr int64_t kStateDim = 32;
constexpr int64_t kEpisodes = 16;
constexpr int64_t kLength = 200;

Dataset make_data() {
  Rng rng(1);
  Dataset d;
  for (int64_t i = 0; i < kEpisodes; ++i) {
    Episode e;
    e.info.name = "demo_" + std::to_string(i);
    e.info.num_samples = kLength;
    e.info.task_id = i % 2;
    e.info.instruction = i % 2 ? "open the top drawer" : "put the bowl on the plate";
    e.info.success = i % 3 != 0;
    e.info.step_limit = 300;
    e.info.num_phases = 4;
    e.actions = NdArray<float>({kLength, kActionDim}, 0.0f);
    e.float_obs["state"] = NdArray<float>({kLength, kStateDim});
    for (auto& v : e.float_obs["state"].values) v = static_cast<float>(rng.normal());
    e.phase.resize(kLength);
    for (int64_t t = 0; t < kLength; ++t) e.phase[static_cast<size_t>(t)] = static_cast<int16_t>(4 * t / kLength);
    e.progress = progress_labels(e.phase, e.info.success, {});
    d.episodes.push_back(std::move(e));
  }
  return d;
}

struct TrainSetup {
  Dataset data = make_data();
  CriticConfig config;
  std::vector<const Episode*> episodes;
  nn::ObservationLayout layout;
  RemainingCostModel costs;
  std::map<int64_t, int64_t> heads{{0, 0}, {1, 1}};
  std::vector<CriticTask> tasks{{0, 4, "a"}, {1, 4, "b"}};
  TrainSetup() {
    std::vector<EpisodeInfo> infos;
    for (const auto& e : data.episodes) {
      episodes.push_back(&e);
      infos.push_back(e.info);
    }
    layout.keys = {{"state", {kStateDim}, false}};
    costs = RemainingCostModel::fit(infos, config.cost);
  }
};

using bench::sgemm_gflops;

// TempEnc's nominal FLOPs per centre: every window token through every layer (in-projection,
// attention scores and context, out-projection, feed-forward), multiply-adds counted as 2.
double temporal_flops_per_centre(const CriticConfig& c) {
  const double W = 2.0 * c.window_radius + 1, F = c.frame_dim, ff = c.temporal_ff;
  return 2.0 * c.temporal_layers * W * (4.0 * F * F + 2.0 * F * ff + 2.0 * W * F);
}

void BM_Sgemm(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  double gflops = 0.0;
  for (auto _ : state) gflops = sgemm_gflops(threads);
  state.counters["GFLOP_per_s"] = gflops;
}

void run_train(benchmark::State& state, int stage) {
  set_torch_threads(static_cast<int>(state.range(0)));
  TrainSetup s;
  s.config.threads = static_cast<int>(state.range(0));  // > 1: in-process shards (critic_trainer.h)
  torch::manual_seed(0);
  GlcCritic model(s.config, s.layout, s.tasks);
  CriticFrames frames(s.episodes, s.layout, s.costs, s.heads, s.config);
  std::vector<int64_t> train;
  for (int64_t i = 0; i < frames.num_episodes(); ++i) train.push_back(i);
  CriticTrainer trainer(model, frames, train, {}, s.config);
  if (stage == 2) trainer.begin_stage2();
  sgemm_gflops(static_cast<int>(state.range(0)));  // measured before, not inside, the timed loop
  auto batches = trainer.epoch_batches();
  size_t next = 0;
  int64_t processed = 0;
  for (auto _ : state) {
    CriticBatch b = frames.batch(batches[next], s.config.chunk_len, s.config.context_radius());
    next = (next + 1) % batches.size();
    benchmark::DoNotOptimize(stage == 1 ? trainer.stage1_step(b) : trainer.stage2_step(b));
    processed += b.valid.sum().item<int64_t>();
  }
  state.SetItemsProcessed(processed);
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(processed), benchmark::Counter::kIsRate);
  if (stage == 1) {
    // Forward and backward of the TempEnc's nominal FLOPs (backward = 2 forwards' GEMMs).
    const int threads = static_cast<int>(state.range(0));
    state.counters["gemm_frac"] = benchmark::Counter(
        static_cast<double>(processed) * 3.0 * temporal_flops_per_centre(s.config) / (sgemm_gflops(threads) * 1e9),
        benchmark::Counter::kIsRate);
  }
}

void BM_CriticTrainStage1(benchmark::State& state) { run_train(state, 1); }
void BM_CriticTrainStage2(benchmark::State& state) { run_train(state, 2); }

// Args: threads, centres per forward pass (CriticConfig::eval_batch_frames). fused:
// CriticConfig::fused_kernels (training is the same either way; labelling takes the native path).
void run_label(benchmark::State& state, bool fused) {
  Dataset data = make_data();
  CriticConfig config;
  config.stage1_epochs = 1;
  config.stage2_epochs = 1;
  config.eval_batch_frames = static_cast<int>(state.range(1));
  config.fused_kernels = fused;
  Critic critic = Critic::train({{"bench", data}}, config);  // sets 1 thread; the benchmark's count follows
  const int threads = static_cast<int>(state.range(0));
  sgemm_gflops(threads);  // measured before, not inside, the timed loop
  set_torch_threads(threads);
  std::vector<const Episode*> episodes;
  for (const auto& e : data.episodes) episodes.push_back(&e);
  benchmark::DoNotOptimize(critic.predict(episodes).data());  // warm-up: allocator, thread pool
  int64_t processed = 0;
  for (auto _ : state) {
    auto predictions = critic.predict(episodes);
    benchmark::DoNotOptimize(predictions.data());
    processed += kEpisodes * kLength;
  }
  state.SetItemsProcessed(processed);
  state.counters["frames_per_s"] = benchmark::Counter(static_cast<double>(processed), benchmark::Counter::kIsRate);
  // Fraction of the sgemm peak: nominal FLOP/s over measured sgemm FLOP/s (1.0 = sgemm-bound).
  state.counters["gemm_frac"] = benchmark::Counter(
      static_cast<double>(processed) * temporal_flops_per_centre(config) / (sgemm_gflops(threads) * 1e9),
      benchmark::Counter::kIsRate);
}

void BM_CriticLabel(benchmark::State& state) { run_label(state, false); }
void BM_CriticLabelFused(benchmark::State& state) { run_label(state, true); }

void BM_LabelFloor(benchmark::State& state) {
  set_torch_threads(1);
  const CriticConfig c;
  const int64_t N = c.eval_batch_frames, W = 2 * c.window_radius + 1, F = c.frame_dim, ff = c.temporal_ff;
  const int64_t H = c.temporal_heads, T = N * W;
  torch::manual_seed(0);
  torch::NoGradGuard no_grad;
  auto r = [](int64_t rows, int64_t cols) { return torch::randn({rows, cols}); };
  struct Gemm {
    torch::Tensor x, w, y;
  };
  // [rows, in] x [out, in]^T for each of the TempEnc's products (see the top of the file).
  std::vector<Gemm> gemms;
  auto add = [&](int64_t rows, int64_t in, int64_t out) { gemms.push_back({r(rows, in), r(out, in), r(rows, out)}); };
  add(N, F, 3 * F);                            // layer 1: q, k, v once per frame
  add(T, F, F), add(T, F, ff), add(T, ff, F);  // layer 1: out-projection, feed-forward
  add(T, F, 2 * F), add(N, F, F);              // layer 2: keys and values; the centre's query
  add(N, F, F), add(N, F, ff), add(N, ff, F);  // layer 2: the centre's out-projection, feed-forward
  torch::Tensor qkv = torch::randn({N, W, 3 * F}), q2 = torch::randn({N, 1, F});
  torch::Tensor pad = torch::zeros({N, W}, torch::kBool);
  torch::Tensor tokens = r(T, F), hidden = r(T, ff), centre = r(N, F), centre_hidden = r(N, ff);
  torch::Tensor gamma = torch::ones({F}), beta = torch::zeros({F});
  const double scaling = 1.0 / std::sqrt(static_cast<double>(F / H));
  for (auto _ : state) {
    for (auto& g : gemms) torch::mm_out(g.y, g.x, g.w.t());
    auto parts = qkv.chunk(3, -1);
    benchmark::DoNotOptimize(nn::window_attention(parts[0] * scaling, parts[1], parts[2], pad, H).data_ptr());
    benchmark::DoNotOptimize(nn::window_attention(q2, parts[1], parts[2], pad, H).data_ptr());
    for (int i = 0; i < 2; ++i) {  // norm1 and norm2 of layer 1 over every token, of layer 2 over the centres
      benchmark::DoNotOptimize(torch::layer_norm(tokens, {F}, gamma, beta).data_ptr());
      benchmark::DoNotOptimize(torch::layer_norm(centre, {F}, gamma, beta).data_ptr());
    }
    benchmark::DoNotOptimize(torch::gelu(hidden).data_ptr());
    benchmark::DoNotOptimize(torch::gelu(centre_hidden).data_ptr());
  }
  state.counters["frames_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations() * N), benchmark::Counter::kIsRate);
}

// The TempEnc's attention between its projections at a labelling pass's size (512 windows of
// 17 tokens, 64 features, 4 heads, a fifth of the keys padding), 1 thread:
// arg 0 as LibTorch ops (head transposes, batched matmuls, masked fill, softmax; what
// temporal_centre ran before nn/window_attention.h), arg 1 nn::window_attention; arg 2 and 3
// the same with a gradient (forward and backward).
void BM_WindowAttention(benchmark::State& state) {
  set_torch_threads(1);
  const bool fused = state.range(0) % 2 == 1, backward = state.range(0) >= 2;
  const int64_t N = 512, W = 17, F = 64, H = 4, d = F / H;
  torch::manual_seed(0);
  torch::Tensor qkv = torch::randn({N, W, 3 * F}).requires_grad_(backward);
  torch::Tensor pad = torch::rand({N, W}) < 0.2;
  pad.select(1, W / 2).fill_(false);
  for (auto _ : state) {
    auto parts = qkv.chunk(3, -1);
    torch::Tensor q = parts[0] * (1.0 / std::sqrt(static_cast<double>(d))), k = parts[1], v = parts[2];
    torch::Tensor context;
    if (fused) {
      context = nn::window_attention(q, k, v, pad, H);
    } else {
      auto heads = [&](const torch::Tensor& t) { return t.reshape({N, W, H, d}).transpose(1, 2); };
      torch::Tensor scores = torch::matmul(heads(q), heads(k).transpose(-2, -1))
                                 .masked_fill(pad.view({N, 1, 1, W}), -std::numeric_limits<float>::infinity());
      context = torch::matmul(torch::softmax(scores, -1), heads(v)).transpose(1, 2).reshape({N, W, F});
    }
    if (backward) {
      context.sum().backward();
      qkv.mutable_grad().reset();
    }
    benchmark::DoNotOptimize(context.data_ptr());
  }
  state.counters["windows_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations() * N), benchmark::Counter::kIsRate);
}

BENCHMARK(BM_Sgemm)->Arg(1)->Arg(2)->Iterations(1)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CriticTrainStage1)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CriticTrainStage2)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CriticLabel)
    ->Args({1, 512})
    ->Args({2, 512})
    ->Args({1, 128})
    ->Args({1, 256})
    ->Args({1, 2048})
    ->Args({2, 2048})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_CriticLabelFused)->Args({1, 512})->Args({2, 512})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_LabelFloor)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_WindowAttention)->DenseRange(0, 3)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();

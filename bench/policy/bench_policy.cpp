// Flow-matching policy throughput at the default model size on state observations:
//   training (chunks per second through Policy::train of 20 or 100 AdamW steps, batch 256, FACD), 1 and 2
//   threads (2: in-process shards, nn/data_parallel_shards.h), and `gemm_frac`: the share of
//   the sgemm rate measured here at the same thread count (support/sgemm_peak.h) that the
//   nominal FLOPs make up: 6 x the weights of every Linear for each velocity term (forward,
//   and a backward of two GEMMs per GEMM; FACD evaluates 1 + (1 - p_drop) x 2/3 terms per
//   chunk on these labels) plus 6 x the encoder's Linear weights per chunk;
//   sampling one action chunk per observation (K = 10 Euler steps) for a batch of 16
//   observations, without guidance, with PR-CFG (2 branches) and FACD (3 branches) in one
//   batched pass per step; and the GEMMs of the same samplings alone (`BM_SampleGemms`, the
//   products FlowPolicy::sample_from_noise runs: per call the observation's, the times' and the
//   branches' shares of the first layer; per Euler step the action's share, every hidden Linear
//   after the first for each branch's rows, and the last Linear once): the ratio of FACD's to
//   the unguided figure there is the arithmetic's, which the sampler's ratio approaches as its
//   per-operator costs shrink;
//   the GEMMs of one FACD training step alone (`BM_StepGemms`, 1 and 2 threads): every
//   Linear's forward product and weight gradient at the step's shapes (the head at
//   256 + 256 x (1 - p_drop) x 2/3 rows, the encoder at 256), and its input gradient for the
//   input columns that lead to trained parameters (none for the encoder's first Linear of
//   each key, whose input is data; f(o) and emb(g) of the head's first: LinearWeight::grad_in),
//   through LibTorch's mm (OpenBLAS), with nothing else. Its chunks/s is a bound on
//   BM_TrainStep's at this model size: a step cannot run faster than its GEMMs do. At 2 threads
//   each shard thread runs its half;
//   the floor of a step (`BM_StepFloor`, 1 and 2 threads): the same GEMMs, plus LibTorch's GELU
//   forward and backward after every hidden Linear (oneDNN's kernels in this LibTorch build)
//   and the optimiser's update and gradient clipping over the model's parameters
//   (nn/fused_adamw.h): the work every step of this model has to do, without the encoder's
//   normalisation, the embeddings, the flow-matching loss and autograd's bookkeeping.
// Run: build/bench/policy/bench_policy --benchmark_min_time=1
#include <benchmark/benchmark.h>

#include <cmath>
#include <map>
#include <string>

#include "nn/data_parallel_shards.h"
#include "nn/fused_adamw.h"
#include "nn/torch_runtime.h"
#include "policy/flow_policy.h"
#include "policy/policy.h"
#include "support/sgemm_peak.h"
#include "support/synthetic_episode.h"

namespace {

pace::Dataset make_data() {
  pace::Dataset data;
  for (int i = 0; i < 8; ++i) {
    pace::Episode e = pace::testing_support::make_episode(120, i, true);
    e.info.name = "demo_" + std::to_string(i);
    data.episodes.push_back(std::move(e));
  }
  return data;
}

pace::LabelsFile make_labels(const pace::Dataset& data) {
  pace::LabelsFile labels;
  for (const auto& e : data.episodes) {
    std::vector<int16_t> condition(static_cast<size_t>(e.length()));
    for (size_t t = 0; t < condition.size(); ++t) condition[t] = static_cast<int16_t>(t % 3);
    labels.episodes[e.info.name].ints["condition"] = condition;
  }
  return labels;
}

// The Linear weights of the model, [out, in], and whether each is the head's (a velocity term's)
// or the encoder's (once per chunk). Embeddings (condition, instruction words) are lookups, not
// GEMMs, and are left out.
struct LinearWeight {
  bool head;
  int64_t in, out;
  bool gelu_after;  // a hidden Linear of an MLP (nn/mlp.h: Linear -> GELU -> ... -> Linear)
  // The input columns a training step needs a gradient for: all of them, except where the
  // input is data (the encoder's first Linear of each key: standardised observations) or
  // partly data (the head's first Linear: of [f(o); emb(tau); emb(g); a^tau] only f(o) and
  // emb(g) lead to trained parameters).
  int64_t grad_in;
};

std::vector<LinearWeight> linear_weights(const pace::PolicyConfig& config, const pace::Policy& policy) {
  pace::FlowPolicy model(config, policy.layout());
  std::vector<LinearWeight> out;
  std::vector<std::pair<std::string, int>> mlp_layer;  // of each weight: its MLP and its index there, or -1
  std::map<std::string, int> last_layer;               // of each MLP: its last Linear's index
  for (const auto& p : model->named_parameters()) {
    const bool lookup =
        p.key().find("embedding") != std::string::npos || p.key().find("instruction") != std::string::npos;
    if (p.value().dim() != 2 || lookup) continue;
    const bool head = p.key().rfind("head.", 0) == 0;
    const int64_t in = p.value().size(1);
    out.push_back({head, in, p.value().size(0), false, in});
    // "<mlp>.layers.<i>.weight": nn::Mlp's Sequential.
    const auto at = p.key().find("layers.");
    const bool projection = p.key().find("project") != std::string::npos;
    if (at == std::string::npos) {
      mlp_layer.emplace_back("", -1);
      if (!head && !projection) out.back().grad_in = 0;  // a key's single Linear, on data
      continue;
    }
    const std::string mlp = p.key().substr(0, at);
    const int index = std::stoi(p.key().substr(at + 7));
    if (index == 0) out.back().grad_in = head ? config.obs_dim + config.condition_embed_dim : 0;
    mlp_layer.emplace_back(mlp, index);
    last_layer[mlp] = std::max(last_layer.count(mlp) ? last_layer[mlp] : 0, index);
  }
  for (size_t i = 0; i < out.size(); ++i) {
    const auto& [mlp, index] = mlp_layer[i];
    out[i].gelu_after = index >= 0 && index != last_layer[mlp];
  }
  return out;
}

// The default FACD configuration, and a policy of its shapes (one optimiser step, trained once):
// for the benchmarks that need the model's sizes, not a trained model.
pace::PolicyConfig shape_config() {
  pace::PolicyConfig config;
  config.objective = pace::PolicyObjective::kFacd;
  config.steps = 1;
  return config;
}

const pace::Policy& shape_policy() {
  static const pace::Dataset data = make_data();
  static const pace::LabelsFile labels = make_labels(data);
  static const pace::Policy policy =
      pace::Policy::train(data, pace::policy_train_request(shape_config(), "bench.h5", "labels.h5"), &labels);
  return policy;
}

// Velocity terms per chunk of a FACD step on these labels (they cycle none / positive /
// negative): the unconditional term, and a conditional one unless the condition is none or dropped.
double facd_terms_per_chunk(const pace::PolicyConfig& config) { return 1.0 + (1.0 - config.drop_prob) * 2.0 / 3.0; }

// Nominal training FLOPs per chunk (see the top of the file).
double train_flops_per_chunk(const pace::PolicyConfig& config, const pace::Policy& policy) {
  double head = 0.0, encoder = 0.0;
  for (const auto& w : linear_weights(config, policy)) (w.head ? head : encoder) += static_cast<double>(w.in * w.out);
  return 6.0 * (facd_terms_per_chunk(config) * head + encoder);
}

void BM_TrainStep(benchmark::State& state) {
  pace::set_torch_threads(static_cast<int>(state.range(0)));
  static const pace::Dataset data = make_data();
  static const pace::LabelsFile labels = make_labels(data);
  pace::PolicyConfig config;
  config.objective = pace::PolicyObjective::kFacd;
  config.threads = static_cast<int>(state.range(0));
  config.steps = static_cast<int>(state.range(1));
  config.fused_kernels = state.range(2) != 0;
  const int threads = static_cast<int>(state.range(0));
  const double gemm_peak = pace::bench::sgemm_gflops(threads) * 1e9;  // before the timed loop
  double flops_per_chunk = 0.0;
  int64_t chunks = 0;
  for (auto _ : state) {
    pace::Policy policy =
        pace::Policy::train(data, pace::policy_train_request(config, "bench.h5", "labels.h5"), &labels);
    benchmark::DoNotOptimize(&policy);
    chunks += static_cast<int64_t>(config.steps) * config.batch_size;
    state.PauseTiming();
    if (flops_per_chunk == 0.0) flops_per_chunk = train_flops_per_chunk(config, policy);
    state.ResumeTiming();
  }
  state.SetItemsProcessed(chunks);
  state.counters["chunks/s"] = benchmark::Counter(static_cast<double>(chunks), benchmark::Counter::kIsRate);
  state.counters["gemm_frac"] =
      benchmark::Counter(static_cast<double>(chunks) * flops_per_chunk / gemm_peak, benchmark::Counter::kIsRate);
}

// The rows and [out, in] weight of every Linear in one FACD training step (see the top).
struct StepGemm {
  int64_t rows, in, out;
  bool gelu_after;
  int64_t grad_in;  // input columns with a gradient (LinearWeight::grad_in)
};

std::vector<StepGemm> step_gemms(const pace::PolicyConfig& config, const pace::Policy& policy) {
  const int64_t batch = config.batch_size;
  const auto head_rows = static_cast<int64_t>(std::lround(static_cast<double>(batch) * facd_terms_per_chunk(config)));
  std::vector<StepGemm> out;
  for (const auto& w : linear_weights(config, policy))
    out.push_back({w.head ? head_rows : batch, w.in, w.out, w.gelu_after, w.grad_in});
  return out;
}

// Operands of one thread's share (rows / shards) of every GEMM.
struct GemmOperands {
  std::vector<torch::Tensor> x, w, w_grad_in, dy, y, dx, dw;
  GemmOperands(const std::vector<StepGemm>& gemms, int shards) {
    for (const auto& g : gemms) {
      const int64_t m = (g.rows + shards - 1) / shards;
      x.push_back(torch::randn({m, g.in}));
      w.push_back(torch::randn({g.out, g.in}));
      dy.push_back(torch::randn({m, g.out}));
      y.push_back(torch::empty({m, g.out}));
      w_grad_in.push_back(w.back().narrow(1, 0, g.grad_in));  // the weight's columns of those inputs
      dx.push_back(torch::empty({m, g.grad_in}));
      dw.push_back(torch::empty({g.out, g.in}));
    }
  }
  void run() {
    for (size_t i = 0; i < x.size(); ++i) {
      torch::mm_out(y[i], x[i], w[i].t());    // forward
      if (dx[i].size(1) > 0) torch::mm_out(dx[i], dy[i], w_grad_in[i]);  // input gradient, where one is needed
      torch::mm_out(dw[i], dy[i].t(), x[i]);  // weight gradient
    }
  }
  // The GELU after every hidden Linear, forward and backward, at the same shapes.
  void run_gelu(const std::vector<StepGemm>& gemms) {
    for (size_t i = 0; i < x.size(); ++i) {
      if (!gemms[i].gelu_after) continue;
      benchmark::DoNotOptimize(torch::gelu(y[i]).data_ptr());
      benchmark::DoNotOptimize(torch::gelu_backward(dy[i], y[i]).data_ptr());
    }
  }
};

void BM_StepGemms(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  pace::set_torch_threads(1);
  const pace::PolicyConfig config = shape_config();
  const pace::Policy& policy = shape_policy();
  const std::vector<StepGemm> gemms = step_gemms(config, policy);
  torch::NoGradGuard no_grad;
  std::vector<GemmOperands> operands;
  for (int s = 0; s < threads; ++s) operands.emplace_back(gemms, threads);
  pace::nn::ShardThreads pool(threads);
  for (auto _ : state) {
    pool.run([&](int shard) { operands[static_cast<size_t>(shard)].run(); });
  }
  const double chunks = static_cast<double>(state.iterations()) * config.batch_size;
  state.counters["chunks/s"] = benchmark::Counter(chunks, benchmark::Counter::kIsRate);
}

void BM_StepFloor(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  pace::set_torch_threads(1);
  const pace::PolicyConfig config = shape_config();
  const pace::Policy& policy = shape_policy();
  const std::vector<StepGemm> gemms = step_gemms(config, policy);
  std::vector<GemmOperands> operands;
  for (int s = 0; s < threads; ++s) operands.emplace_back(gemms, threads);
  // The optimiser over parameters of the model's shapes, with gradients in place.
  pace::FlowPolicy model(config, policy.layout());
  std::vector<torch::Tensor> parameters = model->trainable_parameters();
  for (auto& p : parameters) p.mutable_grad() = torch::randn_like(p);
  pace::nn::FusedAdamW optimizer(parameters, torch::optim::AdamWOptions(config.lr));
  pace::nn::ShardThreads pool(threads);
  if (threads > 1) optimizer.set_threads(&pool);
  torch::NoGradGuard no_grad;
  for (auto _ : state) {
    pool.run([&](int shard) {
      operands[static_cast<size_t>(shard)].run();
      operands[static_cast<size_t>(shard)].run_gelu(gemms);
    });
    pace::nn::clip_grad_norm(parameters, config.grad_clip, threads > 1 ? &pool : nullptr);
    optimizer.step();
  }
  const double chunks = static_cast<double>(state.iterations()) * config.batch_size;
  state.counters["chunks/s"] = benchmark::Counter(chunks, benchmark::Counter::kIsRate);
}

void BM_Sample(benchmark::State& state) {
  pace::set_torch_threads(1);
  static const pace::Dataset data = make_data();
  static const pace::LabelsFile labels = make_labels(data);
  const bool fused = state.range(1) != 0;
  static std::map<bool, pace::Policy> policies;
  if (!policies.count(fused)) {
    pace::PolicyConfig config;
    config.objective = pace::PolicyObjective::kFacd;
    config.steps = 5;
    config.fused_kernels = fused;
    policies.emplace(fused,
                     pace::Policy::train(data, pace::policy_train_request(config, "bench.h5", "labels.h5"), &labels));
  }
  const pace::Policy& policy = policies.at(fused);
  pace::GuidanceRule rule;
  rule.kind = static_cast<pace::GuidanceKind>(state.range(0));
  std::vector<int64_t> frames;
  for (int64_t t = 0; t < 16; ++t) frames.push_back(t);
  uint64_t seed = 0;
  for (auto _ : state) {
    auto chunks = policy.act(data.episodes[0], frames, rule, seed++);
    benchmark::DoNotOptimize(chunks.data());
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations() * frames.size()));
  state.counters["chunks/s"] =
      benchmark::Counter(static_cast<double>(state.iterations() * frames.size()), benchmark::Counter::kIsRate);
}

void BM_SampleGemms(benchmark::State& state) {
  pace::set_torch_threads(1);
  const pace::PolicyConfig config = shape_config();
  const pace::Policy& policy = shape_policy();
  const int64_t branches = state.range(0) + 1, n = 16, steps = 10;  // none 1, PR-CFG 2, FACD 3
  std::vector<LinearWeight> head;
  for (const auto& w : linear_weights(config, policy))
    if (w.head) head.push_back(w);
  const int64_t width = head.front().out, F = config.obs_dim, T = config.time_embed_dim;
  const int64_t G = config.condition_embed_dim, chunk = head.back().out;
  torch::NoGradGuard no_grad;
  struct Gemm {
    torch::Tensor x, w, y;
    void run() { torch::mm_out(y, x, w); }
  };
  auto gemm = [](int64_t rows, int64_t in, int64_t out) {
    return Gemm{torch::randn({rows, in}), torch::randn({in, out}), torch::empty({rows, out})};
  };
  std::vector<Gemm> per_call{gemm(n, F, width), gemm(steps, T, width), gemm(branches, G, width)};
  std::vector<Gemm> per_step{gemm(n, chunk, width)};
  for (size_t i = 1; i + 1 < head.size(); ++i) per_step.push_back(gemm(branches * n, head[i].in, head[i].out));
  if (branches > 1) per_step.push_back(gemm(1, branches, n * head[head.size() - 2].out));  // eq (15) / (17)
  per_step.push_back(gemm(n, head.back().in, chunk));
  for (auto _ : state) {
    for (auto& g : per_call) g.run();
    for (int64_t k = 0; k < steps; ++k)
      for (auto& g : per_step) g.run();
  }
  state.counters["chunks/s"] =
      benchmark::Counter(static_cast<double>(state.iterations() * n), benchmark::Counter::kIsRate);
}

}  // namespace

// Args: threads, optimiser steps per Policy::train (20 as before issue 14's shards; 100 spreads
// the set-up, chunk tables and normalisation, over more steps), fused kernels (1) or LibTorch's
// autograd path (0; PolicyConfig::fused_kernels).
BENCHMARK(BM_TrainStep)
    ->Args({1, 20, 0})
    ->Args({2, 20, 0})
    ->Args({1, 100, 0})
    ->Args({2, 100, 0})
    ->Args({1, 100, 1})
    ->Args({2, 100, 1})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
// Args: threads.
BENCHMARK(BM_StepGemms)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StepFloor)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
// Args: 0 none, 1 PR-CFG (positive), 2 FACD: the order of pace::GuidanceKind; fused kernels (1)
// or LibTorch's operators (0).
BENCHMARK(BM_Sample)
    ->ArgsProduct({{0, 1, 2}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_SampleGemms)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_MAIN();

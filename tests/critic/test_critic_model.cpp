// GLC-Critic model and trainer units: two-hot targets, the softmax-shift property, output
// shapes per variant, padding masks, frozen parameters in stage 2, NaN handling, config,
// checkpoints and compatibility checks.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "core/error.h"
#include "critic/critic.h"
#include "critic/critic_frames.h"
#include "critic/critic_trainer.h"
#include "critic/glc_critic.h"
#include "critic_test_data.h"
#include "nn/torch_runtime.h"
#include "support/synthetic_episode.h"
#include "targets/cost_normalizer.h"

namespace pace {
namespace {

using critic_test::small_config;

std::vector<Episode> two_task_episodes(int per_task, uint64_t seed) {
  Rng rng(seed);
  std::vector<Episode> eps;
  for (int i = 0; i < per_task; ++i) {
    for (int64_t task : {0, 1}) eps.push_back(critic_test::progress_task(task, i % 3 != 0, rng));
  }
  // Task 1 gets 4 phases so the heads differ in width.
  for (auto& e : eps) {
    if (e.info.task_id == 1) e.info.num_phases = 4;
  }
  return eps;
}

struct Fixture {
  std::vector<Episode> episodes;
  std::vector<const Episode*> pointers;
  nn::ObservationLayout layout;
  RemainingCostModel costs;
  std::map<int64_t, int64_t> heads{{0, 0}, {1, 1}};
  std::vector<CriticTask> tasks{{0, 3, "task_0"}, {1, 4, "task_1"}};
  explicit Fixture(int per_task = 4) : episodes(two_task_episodes(per_task, 11)) {
    std::vector<EpisodeInfo> infos;
    for (auto& e : episodes) {
      pointers.push_back(&e);
      infos.push_back(e.info);
    }
    layout.keys = {{"state", {3}, false}};
    layout.instruction = true;
    costs = RemainingCostModel::fit(infos, CostConfig{});
  }
};

TEST(TwoHot, MatchesCostBins) {
  CostBins bins(11);
  torch::Tensor v = torch::tensor({0.0f, 0.03f, 0.5f, 0.97f, 1.0f, 1.3f, -0.2f});
  torch::Tensor t = two_hot_targets(v, 11);
  for (int64_t i = 0; i < v.size(0); ++i) {
    std::vector<float> ref = bins.two_hot(v[i].item<float>());
    for (int64_t j = 0; j < 11; ++j) EXPECT_NEAR(t[i][j].item<float>(), ref[static_cast<size_t>(j)], 1e-6);
    EXPECT_NEAR(t[i].sum().item<float>(), 1.0f, 1e-6);
  }
}

TEST(GlcCritic, SoftmaxShiftDoesNotMoveTheRawExpectation) {
  // Paper, after eq (7): softmax(l + k 1) = softmax(l), so a shared scalar logit shift cannot
  // correct C_raw; the correction has to act on the expectation.
  Fixture fx;
  torch::manual_seed(0);
  CriticConfig cfg = small_config(CriticVariant::kFull);
  GlcCritic model(cfg, fx.layout, fx.tasks);
  CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
  CriticBatch b = frames.batch(frames.chunks_of(0, 16), 16, cfg.context_radius());
  torch::NoGradGuard no_grad;
  CriticOutput before = model->forward(b.input);
  for (auto& item : model->named_parameters()) {
    if (item.key() == "base.layers.2.bias") item.value().add_(37.5);  // F_theta's output layer
  }
  CriticOutput after = model->forward(b.input);
  EXPECT_FALSE(torch::allclose(before.logits, after.logits));
  EXPECT_TRUE(torch::allclose(before.cost_raw, after.cost_raw, 1e-5, 1e-6));
  torch::Tensor l = torch::randn({4, 9});
  EXPECT_TRUE(torch::allclose(torch::softmax(l, 1), torch::softmax(l + 3.0, 1), 1e-6, 1e-7));
}

TEST(GlcCritic, OutputShapesPerVariant) {
  Fixture fx;
  for (CriticVariant v : {CriticVariant::kFull, CriticVariant::kRaw, CriticVariant::kNoTemporal,
                          CriticVariant::kNoMotion, CriticVariant::kNoPhase, CriticVariant::kNoProgress}) {
    SCOPED_TRACE(variant_name(v));
    torch::manual_seed(0);
    CriticConfig cfg = small_config(v);
    GlcCritic model(cfg, fx.layout, fx.tasks);
    CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
    std::vector<FrameChunk> chunks = frames.chunks_of(0, 16);
    auto more = frames.chunks_of(1, 16);  // task 1
    chunks.insert(chunks.end(), more.begin(), more.end());
    CriticBatch b = frames.batch(chunks, 16, cfg.context_radius());
    const int64_t N = static_cast<int64_t>(chunks.size()) * 16;
    torch::NoGradGuard no_grad;
    CriticOutput out = model->forward(b.input);
    EXPECT_EQ(out.logits.sizes(), (std::vector<int64_t>{N, cfg.num_bins}));
    EXPECT_EQ(out.cost_raw.sizes(), (std::vector<int64_t>{N}));
    EXPECT_EQ(out.cost_hat.sizes(), (std::vector<int64_t>{N}));
    EXPECT_TRUE(torch::isfinite(out.cost_hat).all().item<bool>());
    EXPECT_GE(out.cost_raw.min().item<float>(), 0.0f);
    EXPECT_LE(out.cost_raw.max().item<float>(), 1.0f);
    // G_psi starts at zero: C_hat = C_raw before stage 2.
    EXPECT_TRUE(torch::allclose(out.cost_hat, out.cost_raw));
    EXPECT_EQ(out.phase_log_probs.defined(), cfg.uses_phase());
    EXPECT_EQ(out.progress.defined(), cfg.uses_progress());
    if (out.phase_log_probs.defined()) {
      ASSERT_EQ(out.phase_log_probs.sizes(), (std::vector<int64_t>{N, 4}));
      // A task-0 centre has 3 phases: z sums to 1 over them, the padded 4th has no mass.
      torch::Tensor z = out.phase_log_probs.exp();
      const int64_t first_task1 = static_cast<int64_t>(frames.chunks_of(0, 16).size()) * 16;
      EXPECT_NEAR(z[0].narrow(0, 0, 3).sum().item<float>(), 1.0f, 1e-5);
      EXPECT_EQ(z[0][3].item<float>(), 0.0f);
      EXPECT_NEAR(z[first_task1].sum().item<float>(), 1.0f, 1e-5);
    }
    if (out.progress.defined()) {
      EXPECT_GT(out.progress.min().item<float>(), 0.0f);
      EXPECT_LT(out.progress.max().item<float>(), 1.0f);
    }
  }
}

TEST(GlcCritic, PaddingIsMaskedAndChunkingDoesNotMatter) {
  Fixture fx;
  torch::manual_seed(0);
  CriticConfig cfg = small_config(CriticVariant::kFull);
  GlcCritic model(cfg, fx.layout, fx.tasks);
  // Make the correction non-zero so C_hat depends on the temporal branch too.
  {
    torch::NoGradGuard no_grad;
    for (auto& p : model->correction_parameters()) p.normal_(0.0, 0.3);
  }
  model->eval();
  CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
  torch::NoGradGuard no_grad;
  const int64_t ctx = cfg.context_radius();
  // Content at padded positions must not reach any real centre.
  CriticBatch b = frames.batch({{0, -3}}, 16, ctx);
  CriticOutput clean = model->forward(b.input);
  CriticInput noisy = b.input;
  torch::Tensor outside = b.input.outside.reshape({-1}).nonzero().squeeze(1);
  ASSERT_GT(outside.numel(), 0);
  noisy.frames.obs["state"] = b.input.frames.obs["state"].clone();
  noisy.frames.obs["state"].index_fill_(0, outside, 123.0f);
  CriticOutput perturbed = model->forward(noisy);
  torch::Tensor valid = b.valid.nonzero().squeeze(1);
  EXPECT_EQ(valid.numel(), 13);
  EXPECT_TRUE(
      torch::allclose(clean.cost_hat.index_select(0, valid), perturbed.cost_hat.index_select(0, valid), 1e-5, 1e-6));
  EXPECT_TRUE(
      torch::allclose(clean.progress.index_select(0, valid), perturbed.progress.index_select(0, valid), 1e-5, 1e-6));
  // The same frame in differently cut chunks gets the same prediction.
  const int64_t T = frames.length(0);
  CriticBatch whole = frames.batch(frames.chunks_of(0, 128), 128, ctx);
  CriticBatch pieces = frames.batch(frames.chunks_of(0, 8, 5), 8, ctx);
  CriticOutput a = model->forward(whole.input), c = model->forward(pieces.input);
  torch::Tensor pa = a.cost_hat.narrow(0, 0, T);
  torch::Tensor pc = c.cost_hat.index_select(0, pieces.valid.nonzero().squeeze(1));
  EXPECT_TRUE(torch::allclose(pa, pc, 1e-5, 1e-6));
  // But a real neighbour does matter (the window is not ignored).
  CriticInput moved = whole.input;
  moved.frames.obs["state"] = whole.input.frames.obs["state"].clone();
  moved.frames.obs["state"][ctx + 10][0] += 0.5f;
  CriticOutput m = model->forward(moved);
  EXPECT_GT((m.cost_hat[8] - a.cost_hat[8]).abs().item<float>(), 1e-6);
  EXPECT_EQ(m.cost_raw[8].item<float>(), a.cost_raw[8].item<float>());  // C_raw is single-frame
}

// The centre-only TempEnc (batch-first, the last layer for the centre token alone) computes
// what LibTorch's TransformerEncoder computes for the centre row, with padding keys, in eval
// mode and, with dropout 0, in training (values and parameter gradients).
TEST(GlcCritic, CentreOnlyTemporalEncoderEqualsTheTransformerEncoder) {
  Fixture fx;
  for (int layers : {1, 2, 3}) {
    torch::manual_seed(layers);
    CriticConfig cfg = small_config(CriticVariant::kFull);
    cfg.temporal_layers = layers;
    GlcCritic model(cfg, fx.layout, fx.tasks);
    const int64_t N = 37, W = 2 * cfg.window_radius + 1, F = cfg.frame_dim;
    torch::Tensor windows = torch::randn({N, W, F});
    torch::Tensor pad = torch::rand({N, W}) < 0.3;
    pad.select(1, cfg.window_radius).fill_(false);  // as forward(): the centre is never padding
    for (bool training : {false, true}) {
      model->train(training);
      model->zero_grad();
      torch::Tensor fast = model->temporal_centre(windows, pad);
      std::vector<torch::Tensor> fast_grads;
      if (training) {
        (fast * torch::linspace(-1.0, 1.0, F)).sum().backward();
        for (auto& p : model->parameters())
          fast_grads.push_back(p.grad().defined() ? p.grad().clone() : torch::Tensor());
        model->zero_grad();
      }
      torch::Tensor reference = model->temporal_centre_reference(windows, pad);
      ASSERT_EQ(fast.sizes(), reference.sizes());
      EXPECT_TRUE(torch::allclose(fast, reference, 1e-5, 1e-5))
          << "layers " << layers << ": " << (fast - reference).abs().max().item<float>();
      if (training) {
        (reference * torch::linspace(-1.0, 1.0, F)).sum().backward();
        auto params = model->parameters();
        int compared = 0;
        for (size_t i = 0; i < params.size(); ++i) {
          if (!params[i].grad().defined() || !fast_grads[i].defined()) continue;
          EXPECT_TRUE(torch::allclose(fast_grads[i], params[i].grad(), 1e-4, 1e-5)) << "parameter " << i;
          ++compared;
        }
        EXPECT_GT(compared, 8 * layers);
      }
    }
  }
}

CriticConfig full_config_with_layers(int layers) {
  CriticConfig cfg = small_config(CriticVariant::kFull);
  cfg.temporal_layers = layers;
  return cfg;
}

// forward() hands temporal_centre the first layer's in-projection computed per frame and per
// position (first_layer_projection): the same centre outputs, and the same gradients of the
// parameters and of the frames, as LibTorch's TransformerEncoder on the windows themselves.
TEST(GlcCritic, PerFrameFirstProjectionEqualsTheTransformerEncoderOnTheWindows) {
  Fixture fx;
  for (int layers : {1, 2}) {
    torch::manual_seed(10 + layers);
    const CriticConfig cfg = full_config_with_layers(layers);
    GlcCritic model(cfg, fx.layout, fx.tasks);
    const int64_t C = 3, L = 6, r = cfg.window_radius, W = 2 * r + 1, F = cfg.frame_dim, N = C * L;
    torch::Tensor span = torch::randn({C, L + 2 * r, F}).requires_grad_(true);
    torch::Tensor pad = torch::rand({N, W}) < 0.3;
    pad.select(1, r).fill_(false);
    for (bool training : {false, true}) {
      model->train(training);
      model->zero_grad();
      auto windows = [&] {
        return span.unfold(1, W, 1).permute({0, 1, 3, 2}).reshape({N, W, F}) + model->positions().unsqueeze(0);
      };
      torch::Tensor weights = torch::linspace(-1.0, 1.0, F);
      torch::Tensor fast = model->temporal_centre(windows(), pad, model->first_layer_projection(span));
      torch::Tensor reference = model->temporal_centre_reference(windows(), pad);
      ASSERT_EQ(fast.sizes(), reference.sizes());
      EXPECT_TRUE(torch::allclose(fast, reference, 1e-5, 1e-5))
          << "layers " << layers << ": " << (fast - reference).abs().max().item<float>();
      if (!training) continue;
      (fast * weights).sum().backward();
      std::vector<torch::Tensor> fast_grads;
      for (auto& p : model->parameters()) fast_grads.push_back(p.grad().defined() ? p.grad().clone() : torch::Tensor());
      torch::Tensor fast_span_grad = span.grad().clone();
      model->zero_grad();
      span.mutable_grad().reset();
      (reference * weights).sum().backward();
      EXPECT_TRUE(torch::allclose(fast_span_grad, span.grad(), 1e-4, 1e-5));
      auto params = model->parameters();
      int compared = 0;
      for (size_t i = 0; i < params.size(); ++i) {
        EXPECT_EQ(fast_grads[i].defined(), params[i].grad().defined()) << "parameter " << i;
        if (!params[i].grad().defined() || !fast_grads[i].defined()) continue;
        EXPECT_TRUE(torch::allclose(fast_grads[i], params[i].grad(), 1e-4, 1e-5)) << "parameter " << i;
        ++compared;
      }
      EXPECT_GT(compared, 8 * layers);
      span.mutable_grad().reset();
    }
  }
}

// Labelling (no gradient) takes other paths through the same arithmetic: the positions added
// to the window view, the first layer's attention over the projection's two parts
// (nn::window_attention_unfolded). The outputs are the bits of the path training takes.
TEST(GlcCritic, InferenceGivesTheBitsOfTheTrainingPath) {
  Fixture fx;
  for (int layers : {1, 2}) {
    torch::manual_seed(20 + layers);
    const CriticConfig cfg = full_config_with_layers(layers);
    GlcCritic model(cfg, fx.layout, fx.tasks);
    model->eval();
    CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
    CriticBatch batch = frames.batch(frames.chunks_of(0, 16), 16, cfg.context_radius());
    CriticOutput with_graph = model->forward(batch.input);
    torch::NoGradGuard no_grad;
    CriticOutput without = model->forward(batch.input);
    EXPECT_TRUE(torch::equal(with_graph.cost_hat.detach(), without.cost_hat)) << "layers " << layers;
    EXPECT_TRUE(torch::equal(with_graph.delta.detach(), without.delta)) << "layers " << layers;
    EXPECT_TRUE(torch::equal(with_graph.progress.detach(), without.progress)) << "layers " << layers;
  }
}

TEST(CriticTrainer, StageTwoMovesOnlyTheCorrection) {
  Fixture fx;
  for (bool learn_lambda : {false, true}) {
    SCOPED_TRACE(learn_lambda);
    torch::manual_seed(0);
    CriticConfig cfg = small_config(CriticVariant::kFull);
    cfg.learn_lambda = learn_lambda;
    GlcCritic model(cfg, fx.layout, fx.tasks);
    CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
    std::vector<int64_t> train;
    for (int64_t i = 0; i < frames.num_episodes(); ++i) train.push_back(i);
    CriticTrainer trainer(model, frames, train, {}, cfg);
    for (const auto& chunks : trainer.epoch_batches())
      trainer.stage1_step(frames.batch(chunks, cfg.chunk_len, cfg.context_radius()));
    std::map<std::string, torch::Tensor> before;
    for (const auto& item : model->named_parameters()) before[item.key()] = item.value().detach().clone();
    for (const auto& item : model->named_buffers()) before["buffer:" + item.key()] = item.value().detach().clone();
    std::set<const void*> correction;
    for (auto& p : model->correction_parameters()) correction.insert(p.unsafeGetTensorImpl());
    trainer.begin_stage2();
    for (int round = 0; round < 2; ++round) {
      for (const auto& chunks : trainer.epoch_batches())
        trainer.stage2_step(frames.batch(chunks, cfg.chunk_len, cfg.context_radius()));
    }
    int moved = 0, frozen = 0;
    for (const auto& item : model->named_parameters()) {
      const bool is_correction = correction.count(item.value().unsafeGetTensorImpl()) != 0;
      const bool same = torch::equal(before.at(item.key()), item.value());
      if (is_correction) {
        moved += same ? 0 : 1;
      } else {
        ++frozen;
        EXPECT_TRUE(same) << item.key() << " moved in stage 2";
      }
    }
    for (const auto& item : model->named_buffers())
      EXPECT_TRUE(torch::equal(before.at("buffer:" + item.key()), item.value()));
    EXPECT_GT(frozen, 10);
    EXPECT_GE(moved, 4);  // both tasks' G_psi (weights and biases of both layers)
    if (learn_lambda) {
      EXPECT_NE(model->lambda().item<float>(), 1.0f);
    } else {
      EXPECT_EQ(model->lambda().item<float>(), 1.0f);
    }
  }
}

TEST(CriticTrainer, StageOneLossesAreMasked) {
  Fixture fx;
  torch::manual_seed(0);
  CriticConfig cfg = small_config(CriticVariant::kFull);
  GlcCritic model(cfg, fx.layout, fx.tasks);
  CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
  CriticBatch b = frames.batch({{0, -5}, {1, 30}}, 32, cfg.context_radius());
  torch::NoGradGuard no_grad;
  CriticOutput out = model->forward(b.input);
  Stage1Losses l = stage1_losses(out, b, cfg);
  // By hand over the valid centres only.
  torch::Tensor valid = b.valid.nonzero().squeeze(1);
  torch::Tensor ce = -(two_hot_targets(b.cost_norm.index_select(0, valid), cfg.num_bins) *
                       torch::log_softmax(out.logits.index_select(0, valid), 1))
                          .sum(1)
                          .mean();
  EXPECT_NEAR(l.cost.item<float>(), ce.item<float>(), 1e-5);
  torch::Tensor known = b.valid.logical_and(torch::isfinite(b.progress)).nonzero().squeeze(1);
  ASSERT_LT(known.numel(), valid.numel());  // the failed episode's last phase has no progress label
  EXPECT_TRUE(torch::isfinite(l.total).item<bool>());
  EXPECT_NEAR(l.total.item<float>(), (l.cost + cfg.alpha_z * l.phase + cfg.alpha_p * l.progress).item<float>(), 1e-5);
}

// In-process shards (threads > 1, issue 14): a stage-1 and a stage-2 step of a trainer with 2
// and 3 shards leave the master with the one-thread gradient up to float summation order, and
// the same loss; validation figures over shards are the one-thread ones. Two runs at one
// shard count give the same bits.
TEST(CriticTrainer, InProcessShardsGiveTheWholeBatchGradient) {
  Fixture fx;
  struct Step {
    double loss = 0.0;
    std::pair<double, double> valid;
    std::vector<torch::Tensor> grads;
  };
  auto step = [&](int threads, int stage) {
    CriticConfig cfg = small_config(CriticVariant::kFull);
    cfg.threads = threads;
    torch::manual_seed(0);
    GlcCritic model(cfg, fx.layout, fx.tasks);
    CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
    std::vector<int64_t> train, valid;
    for (int64_t i = 0; i < frames.num_episodes(); ++i) (i % 4 == 3 ? valid : train).push_back(i);
    CriticTrainer trainer(model, frames, train, valid, cfg);
    EXPECT_EQ(trainer.shards(), threads);
    const auto batches = trainer.epoch_batches();
    if (stage == 2) trainer.begin_stage2();
    Step out;
    out.valid = trainer.evaluate(stage, valid);  // before the step: the same weights everywhere
    out.loss = stage == 1 ? trainer.stage1_step(frames.batch(batches[0], cfg.chunk_len, cfg.context_radius()))
                          : trainer.stage2_step(frames.batch(batches[0], cfg.chunk_len, cfg.context_radius()));
    for (auto& p : stage == 1 ? model->stage1_parameters() : model->correction_parameters()) {
      EXPECT_TRUE(p.grad().defined());
      out.grads.push_back(p.grad().defined() ? p.grad().clone() : torch::Tensor());
    }
    return out;
  };
  for (int stage : {1, 2}) {
    const Step one = step(1, stage);
    for (int threads : {2, 3}) {
      const std::string what = "stage " + std::to_string(stage) + ", " + std::to_string(threads) + " shards";
      const Step sharded = step(threads, stage);
      EXPECT_NEAR(sharded.loss, one.loss, 1e-5 * std::max(1.0, std::abs(one.loss))) << what;
      EXPECT_NEAR(sharded.valid.first, one.valid.first, 1e-6 * std::max(1.0, std::abs(one.valid.first))) << what;
      EXPECT_NEAR(sharded.valid.second, one.valid.second, 1e-6 * std::max(1.0, one.valid.second)) << what;
      ASSERT_EQ(sharded.grads.size(), one.grads.size());
      double worst = 0.0;
      for (size_t i = 0; i < one.grads.size(); ++i) {
        if (!one.grads[i].defined() || !sharded.grads[i].defined()) continue;
        const double scale = std::max(1e-3, one.grads[i].abs().max().item<double>());
        worst = std::max(worst, (sharded.grads[i] - one.grads[i]).abs().max().item<double>() / scale);
      }
      EXPECT_LT(worst, 1e-5) << what;
      const Step again = step(threads, stage);
      EXPECT_EQ(again.loss, sharded.loss) << what;
      for (size_t i = 0; i < again.grads.size(); ++i) EXPECT_TRUE(torch::equal(again.grads[i], sharded.grads[i]));
    }
  }
}

// Labelling runs its passes concurrently on LibTorch's threads: the predictions are the same
// bits at 1 and 2 threads, and the same as one pass over everything up to summation order.
TEST(Critic, PredictionsDoNotDependOnThreadsOrPassSize) {
  Fixture fx(6);
  CriticConfig cfg = small_config(CriticVariant::kFull);
  cfg.stage1_epochs = 2;
  cfg.stage2_epochs = 1;
  Dataset data;
  data.episodes = fx.episodes;
  Critic critic = Critic::train({{"threads.h5", data}}, cfg);
  std::vector<const Episode*> episodes;
  for (const auto& e : data.episodes) episodes.push_back(&e);
  const int saved = torch_threads();
  set_torch_threads(1);
  auto one = critic.predict(episodes);
  set_torch_threads(2);
  auto two = critic.predict(episodes);
  set_torch_threads(saved);
  ASSERT_EQ(one.size(), two.size());
  for (size_t i = 0; i < one.size(); ++i) {
    EXPECT_EQ(one[i].cost_hat_norm, two[i].cost_hat_norm) << "episode " << i;
    EXPECT_EQ(one[i].cost_raw_norm, two[i].cost_raw_norm) << "episode " << i;
    EXPECT_EQ(one[i].phase_pred, two[i].phase_pred) << "episode " << i;
    for (size_t t = 0; t < one[i].progress_pred.size(); ++t)
      EXPECT_EQ(one[i].progress_pred[t], two[i].progress_pred[t]) << "episode " << i << " frame " << t;
  }
  // Several passes were run (so the concurrent path was taken), and they agree with a model
  // forward over one whole episode at a time.
  ASSERT_GT(static_cast<int64_t>(fx.episodes.size()) * fx.episodes[0].length(),
            static_cast<int64_t>(cfg.eval_batch_frames));
  std::vector<CriticPrediction> single;
  for (const Episode* e : episodes) single.push_back(critic.predict(*e));
  for (size_t i = 0; i < one.size(); ++i) {
    ASSERT_EQ(one[i].cost_hat_norm.size(), single[i].cost_hat_norm.size());
    for (size_t t = 0; t < one[i].cost_hat_norm.size(); ++t)
      EXPECT_NEAR(one[i].cost_hat_norm[t], single[i].cost_hat_norm[t], 1e-5);
  }
}

TEST(Critic, NonFiniteTrainingIsAnErrorBeforeAnyWrite) {
  Fixture fx;
  CriticConfig cfg = small_config(CriticVariant::kRaw);
  cfg.stage1_epochs = 2;
  Dataset data;
  data.episodes = fx.episodes;
  data.episodes[1].float_obs["state"].at(3, 0) = std::numeric_limits<float>::quiet_NaN();
  try {
    Critic::train({{"bad.h5", data}}, cfg);
    FAIL() << "training on NaN observations must fail";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("non-finite"), std::string::npos) << e.what();
  }
}

TEST(Critic, VariantNeedsPhaseLabels) {
  Fixture fx;
  Dataset data;
  data.episodes = fx.episodes;
  for (auto& e : data.episodes) e.phase.assign(e.phase.size(), -1);
  CriticConfig cfg = small_config(CriticVariant::kFull);
  EXPECT_THROW(Critic::train({{"nophase.h5", data}}, cfg), Error);
}

TEST(Critic, CheckpointRoundTripAndCompatibility) {
  Fixture fx(3);
  CriticConfig cfg = small_config(CriticVariant::kFull);
  cfg.stage1_epochs = 2;
  cfg.stage2_epochs = 2;
  Dataset data;
  data.episodes = fx.episodes;
  for (size_t i = 0; i < data.episodes.size(); ++i) data.episodes[i].info.name = "demo_" + std::to_string(i);
  data.info.masks["valid"] = {"demo_0", "demo_1"};
  Critic critic = Critic::train({{"mem.h5", data}}, cfg);
  EXPECT_EQ(critic.validation_episodes(), (std::vector<std::string>{"mem.h5#demo_0", "mem.h5#demo_1"}));
  ASSERT_EQ(critic.tasks().size(), 2u);
  EXPECT_EQ(critic.tasks()[1].num_phases, 4);
  EXPECT_EQ(critic.training_log().front().stage, 1);
  EXPECT_EQ(critic.training_log().back().stage, 2);
  auto dir = testing_support::scratch_dir("critic_ckpt");
  const std::string path = (dir / "critic.pt").string();
  critic.save(path);
  Critic loaded = Critic::load(path);
  EXPECT_EQ(loaded.config().to_json(), critic.config().to_json());
  EXPECT_EQ(loaded.cost_model().to_json(), critic.cost_model().to_json());
  CriticPrediction a = critic.predict(data.episodes[2]);
  CriticPrediction b = loaded.predict(data.episodes[2]);
  EXPECT_EQ(a.cost_hat, b.cost_hat);
  EXPECT_EQ(a.phase_pred, b.phase_pred);
  ASSERT_EQ(a.cost_hat.size(), static_cast<size_t>(data.episodes[2].length()));
  // Return units: the inverse map of the normalised prediction.
  const double scale = critic.cost_model().normalizer().max_cost(data.episodes[2].info.task_id);
  EXPECT_NEAR(a.cost_hat[5], a.cost_hat_norm[5] * scale, 1e-6 * scale);

  Episode unknown_task = data.episodes[0];
  unknown_task.info.task_id = 9;
  EXPECT_THROW(loaded.predict(unknown_task), Error);
  Episode wrong_dim = data.episodes[0];
  wrong_dim.float_obs["state"] = NdArray<float>({wrong_dim.length(), 4}, 0.0f);
  try {
    loaded.predict(wrong_dim);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.context().key, "obs/state");
  }
  Episode missing = data.episodes[0];
  missing.float_obs.clear();
  missing.float_obs["proprio"] = NdArray<float>({missing.length(), 3}, 0.0f);
  EXPECT_THROW(loaded.predict(missing), Error);
  EXPECT_THROW(Critic::load((dir / "nothing.pt").string()), Error);
  std::filesystem::remove_all(dir);
}

TEST(Critic, EveryVariantTrainsSavesAndLoads) {
  Fixture fx(2);
  Dataset data;
  data.episodes = fx.episodes;
  auto dir = testing_support::scratch_dir("critic_variants");
  for (CriticVariant v : {CriticVariant::kFull, CriticVariant::kRaw, CriticVariant::kNoTemporal,
                          CriticVariant::kNoMotion, CriticVariant::kNoPhase, CriticVariant::kNoProgress}) {
    SCOPED_TRACE(variant_name(v));
    CriticConfig cfg = small_config(v);
    cfg.stage1_epochs = 1;
    cfg.stage2_epochs = 1;
    cfg.learn_lambda = v == CriticVariant::kNoMotion;
    Critic critic = Critic::train({{"mem.h5", data}}, cfg);
    const std::string path = (dir / (variant_name(v) + ".pt")).string();
    critic.save(path);
    CriticPrediction p = Critic::load(path).predict(data.episodes[0]);
    EXPECT_EQ(p.cost_hat, critic.predict(data.episodes[0]).cost_hat);
    for (double c : p.cost_hat) EXPECT_TRUE(std::isfinite(c));
    EXPECT_EQ(p.phase_pred.front() >= 0, cfg.uses_phase());
    EXPECT_EQ(std::isfinite(p.progress_pred.front()), cfg.uses_progress());
    if (v == CriticVariant::kRaw) {
      EXPECT_EQ(p.cost_hat, p.cost_raw);
    }
    EXPECT_EQ(critic.training_log().back().stage, v == CriticVariant::kRaw ? 1 : 2);
  }
  std::filesystem::remove_all(dir);
}

TEST(Critic, ImageObservationsTrainThroughTheCnn) {
  Dataset data;
  for (int64_t i = 0; i < 4; ++i)
    data.episodes.push_back(testing_support::make_episode(24, i, i % 2 == 0, /*image_size=*/8));
  CriticConfig cfg = small_config(CriticVariant::kFull);
  cfg.stage1_epochs = 1;
  cfg.stage2_epochs = 1;
  cfg.encoder.obs_keys = {"agentview_rgb", "proprio"};
  Critic critic = Critic::train({{"images.h5", data}}, cfg);
  EXPECT_EQ(critic.layout().key_names(), (std::vector<std::string>{"agentview_rgb", "proprio"}));
  EXPECT_TRUE(critic.read_options().images);
  EXPECT_EQ(critic.read_options().only_obs_keys, (std::set<std::string>{"agentview_rgb", "proprio"}));
  CriticPrediction p = critic.predict(data.episodes[1]);
  ASSERT_EQ(p.cost_hat.size(), 24u);
  for (double c : p.cost_hat) EXPECT_TRUE(std::isfinite(c));
  Episode no_images = data.episodes[1];
  no_images.image_obs.clear();
  EXPECT_THROW(critic.predict(no_images), Error);
}

TEST(CriticConfig, TomlOverlayAndJson) {
  ConfigDocument doc =
      ConfigDocument::from_string("[critic]\nvariant = \"no-motion\"\nwindow_radius = 4\nlambda = 0.5\n");
  ConfigSection s = doc.section("critic");
  CriticConfig c;
  c.overlay(s);
  EXPECT_EQ(c.variant, CriticVariant::kNoMotion);
  EXPECT_EQ(c.window_radius, 4);
  EXPECT_EQ(c.context_radius(), 4);
  EXPECT_DOUBLE_EQ(c.lambda, 0.5);
  CriticConfig back = CriticConfig::from_json(c.to_json());
  EXPECT_EQ(back.to_json(), c.to_json());
  ConfigDocument typo = ConfigDocument::from_string("[critic]\nwindow_radus = 4\n", "typo.toml");
  ConfigSection t = typo.section("critic");
  try {
    CriticConfig d;
    d.overlay(t);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.context().file, "typo.toml");
    EXPECT_EQ(e.context().key, "critic.window_radus");
  }
  EXPECT_THROW(parse_variant("fancy"), Error);
  CriticConfig raw;
  raw.variant = CriticVariant::kRaw;
  EXPECT_EQ(raw.context_radius(), 0);
  CriticConfig no_temporal;
  no_temporal.variant = CriticVariant::kNoTemporal;
  EXPECT_EQ(no_temporal.context_radius(), 1);
}

}  // namespace
}  // namespace pace

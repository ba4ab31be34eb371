// The critic's fused labelling path (CriticConfig::fused_kernels: GlcCriticImpl::forward_labelling,
// nn/temporal_encoder_kernel.h, nn::fused_mlp) against the LibTorch path (forward(), the
// reference) on random weights and inputs: every output labelling reads (l_raw, C_raw, Delta,
// C_hat, the phase probabilities, p) for every variant, several window radii, layer counts and
// widths, chunks with padding at both ends, and centres picked out of order; then whole
// Critic::predict calls on a trained critic, at one and two threads; and the config key's TOML,
// JSON and old-checkpoint behaviour. Tolerance, as stated in nn/temporal_encoder_kernel.h and
// glc_critic.h: within 1e-5 of each output's scale (its largest |value| in the reference, at
// least 1); the phase head is compared as probabilities, whose scale is 1.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "core/config.h"
#include "critic/critic.h"
#include "critic/critic_frames.h"
#include "critic/glc_critic.h"
#include "critic_test_data.h"
#include "nn/torch_runtime.h"

namespace pace {
namespace {

constexpr double kTolerance = 1e-5;  // of the values' scale

double scaled_error(const torch::Tensor& fast, const torch::Tensor& reference) {
  const double scale = std::max(1.0, reference.abs().max().item<double>());
  return (fast - reference).abs().max().item<double>() / scale;
}

std::vector<Episode> episodes(uint64_t seed) {
  Rng rng(seed);
  std::vector<Episode> eps;
  for (int i = 0; i < 3; ++i) {
    for (int64_t task : {0, 1}) eps.push_back(critic_test::progress_task(task, i % 2 == 0, rng));
  }
  for (auto& e : eps) {
    if (e.info.task_id == 1) e.info.num_phases = 4;  // heads of different widths
  }
  return eps;
}

struct Fixture {
  std::vector<Episode> data = episodes(5);
  std::vector<const Episode*> pointers;
  nn::ObservationLayout layout;
  RemainingCostModel costs;
  std::map<int64_t, int64_t> heads{{0, 0}, {1, 1}};
  std::vector<CriticTask> tasks{{0, 3, "task_0"}, {1, 4, "task_1"}};
  Fixture() {
    std::vector<EpisodeInfo> infos;
    for (auto& e : data) {
      pointers.push_back(&e);
      infos.push_back(e.info);
    }
    layout.keys = {{"state", {3}, false}};
    layout.instruction = true;
    costs = RemainingCostModel::fit(infos, CostConfig{});
  }
};

struct Shape {
  int radius, layers, frame_dim, heads, feed_forward;
};

TEST(GlcCritic, FusedLabellingEqualsTheLibTorchForward) {
  Fixture fx;
  const std::vector<CriticVariant> variants = {CriticVariant::kFull,       CriticVariant::kRaw,
                                               CriticVariant::kNoTemporal, CriticVariant::kNoMotion,
                                               CriticVariant::kNoPhase,    CriticVariant::kNoProgress};
  const std::vector<Shape> shapes = {{5, 1, 32, 2, 64}, {8, 2, 64, 4, 128}, {2, 3, 32, 4, 48}};
  int case_index = 0;
  for (CriticVariant variant : variants) {
    for (const Shape& s : shapes) {
      if (variant != CriticVariant::kFull && s.layers != 2) continue;  // the variants at the default depth
      CriticConfig cfg = critic_test::small_config(variant);
      cfg.window_radius = s.radius;
      cfg.temporal_layers = s.layers;
      cfg.frame_dim = s.frame_dim;
      cfg.temporal_heads = s.heads;
      cfg.temporal_ff = s.feed_forward;
      torch::manual_seed(40 + case_index);
      GlcCritic model(cfg, fx.layout, fx.tasks);
      {
        // Random weights everywhere: the correction (zero at initialisation), the biases and the
        // LayerNorm affines, so that every term of C_hat and every folded bias counts.
        torch::NoGradGuard no_grad;
        for (auto& item : model->named_parameters()) {
          const std::string& name = item.key();
          torch::Tensor& p = item.value();
          if (name.find("correction") != std::string::npos || name.find("bias") != std::string::npos)
            p.normal_(0.0, 0.3);
          if (name.find("norm") != std::string::npos && name.find("weight") != std::string::npos) p.uniform_(0.5, 1.5);
        }
      }
      model->eval();
      CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
      // Chunks of 16 centres shifted by 5: padding before the first frame and after the last.
      std::vector<FrameChunk> chunks;
      for (int64_t e = 0; e < frames.num_episodes(); ++e) {
        auto c = frames.chunks_of(e, 16, 5);
        chunks.insert(chunks.end(), c.begin(), c.end());
      }
      CriticBatch b = frames.batch(chunks, 16, cfg.context_radius());
      torch::NoGradGuard no_grad;
      // The real centres, reversed (any order, any subset).
      torch::Tensor centres = b.valid.nonzero().squeeze(1).flip(0);
      ASSERT_GT(centres.numel(), 100);
      ASSERT_LT(centres.numel(), b.valid.numel());
      CriticOutput reference = model->forward(b.input);
      CriticOutput fast = model->forward_labelling(b.input, centres);
      auto rows = [&](const torch::Tensor& t) { return t.index_select(0, centres); };
      const std::string what = variant_name(variant) + ", r " + std::to_string(s.radius) + ", " +
                               std::to_string(s.layers) + " layers, F " + std::to_string(s.frame_dim);
      EXPECT_LE(scaled_error(fast.logits, rows(reference.logits)), kTolerance) << what;
      EXPECT_LE(scaled_error(fast.cost_raw, rows(reference.cost_raw)), kTolerance) << what;
      EXPECT_LE(scaled_error(fast.delta, rows(reference.delta)), kTolerance) << what;
      EXPECT_LE(scaled_error(fast.cost_hat, rows(reference.cost_hat)), kTolerance) << what;
      ASSERT_EQ(fast.phase_log_probs.defined(), reference.phase_log_probs.defined()) << what;
      if (fast.phase_log_probs.defined()) {
        EXPECT_LE(scaled_error(fast.phase_log_probs.exp(), rows(reference.phase_log_probs).exp()), kTolerance) << what;
        // Beyond task 0's three phases, the padding value itself.
        EXPECT_TRUE(torch::equal(fast.phase_log_probs.le(-1e3), rows(reference.phase_log_probs).le(-1e3))) << what;
      }
      ASSERT_EQ(fast.progress.defined(), reference.progress.defined()) << what;
      if (fast.progress.defined()) {
        EXPECT_LE(scaled_error(fast.progress, rows(reference.progress)), kTolerance) << what;
      }
      if (variant != CriticVariant::kRaw) {
        EXPECT_GT(reference.delta.abs().max().item<double>(), 1e-3) << what;  // the correction is live
      }
      ++case_index;
    }
  }
}

TEST(GlcCritic, FusedLabellingIsInferenceOnly) {
  Fixture fx;
  CriticConfig cfg = critic_test::small_config(CriticVariant::kFull);
  GlcCritic model(cfg, fx.layout, fx.tasks);
  model->eval();
  CriticFrames frames(fx.pointers, fx.layout, fx.costs, fx.heads, cfg);
  CriticBatch b = frames.batch(frames.chunks_of(0, 16), 16, cfg.context_radius());
  torch::Tensor centres = b.valid.nonzero().squeeze(1);
  EXPECT_THROW(model->forward_labelling(b.input, centres), Error);  // a graph would be wanted
  torch::NoGradGuard no_grad;
  cfg.dropout = 0.1;
  GlcCritic with_dropout(cfg, fx.layout, fx.tasks);
  with_dropout->train();
  EXPECT_THROW(with_dropout->forward_labelling(b.input, centres), Error);
  with_dropout->eval();
  EXPECT_NO_THROW(with_dropout->forward_labelling(b.input, centres));
}

// Training does not read the key (the same critic either way); Critic::predict on the fused
// path gives the reference's labels within tolerance, and the same bits at one and two threads.
TEST(Critic, FusedKernelsLabelAsTheReference) {
  Fixture fx;
  CriticConfig cfg = critic_test::small_config(CriticVariant::kFull);
  cfg.temporal_layers = 2;
  cfg.stage1_epochs = 2;
  cfg.stage2_epochs = 2;
  cfg.eval_chunk_len = 16;
  cfg.eval_batch_frames = 64;  // several passes, so that two threads run them concurrently
  Dataset data;
  data.episodes = fx.data;
  Critic reference = Critic::train({{"mem.h5", data}}, cfg);
  cfg.fused_kernels = true;
  Critic fused = Critic::train({{"mem.h5", data}}, cfg);
  ASSERT_EQ(reference.training_log().size(), fused.training_log().size());
  for (size_t i = 0; i < reference.training_log().size(); ++i)
    EXPECT_EQ(reference.training_log()[i].train_loss, fused.training_log()[i].train_loss) << "epoch " << i;
  const int saved = torch_threads();
  set_torch_threads(1);
  auto expected = reference.predict(fx.pointers);
  auto one = fused.predict(fx.pointers);
  set_torch_threads(2);
  auto two = fused.predict(fx.pointers);
  set_torch_threads(saved);
  ASSERT_EQ(expected.size(), one.size());
  for (size_t e = 0; e < expected.size(); ++e) {
    const CriticPrediction &x = expected[e], &y = one[e];
    ASSERT_EQ(x.cost_hat_norm.size(), y.cost_hat_norm.size());
    for (size_t t = 0; t < x.cost_hat_norm.size(); ++t) {
      EXPECT_NEAR(y.cost_hat_norm[t], x.cost_hat_norm[t], kTolerance) << "episode " << e << " frame " << t;
      EXPECT_NEAR(y.cost_raw_norm[t], x.cost_raw_norm[t], kTolerance) << "episode " << e << " frame " << t;
      EXPECT_NEAR(y.progress_pred[t], x.progress_pred[t], kTolerance) << "episode " << e << " frame " << t;
      EXPECT_EQ(y.phase_pred[t], x.phase_pred[t]) << "episode " << e << " frame " << t;
    }
    EXPECT_EQ(two[e].cost_hat_norm, y.cost_hat_norm) << "episode " << e;
    EXPECT_EQ(two[e].cost_raw_norm, y.cost_raw_norm) << "episode " << e;
    EXPECT_EQ(two[e].phase_pred, y.phase_pred) << "episode " << e;
  }
}

TEST(CriticConfig, FusedKernelsKeyAndOldCheckpoints) {
  ConfigDocument doc = ConfigDocument::from_string("[critic]\nfused_kernels = true\n");
  ConfigSection s = doc.section("critic");
  CriticConfig c;
  EXPECT_FALSE(c.fused_kernels);  // the reference path by default
  c.overlay(s);
  EXPECT_TRUE(c.fused_kernels);
  EXPECT_TRUE(CriticConfig::from_json(c.to_json()).fused_kernels);
  // A checkpoint's configuration written before the key existed labels on the reference path.
  nlohmann::json old = nlohmann::json::parse(c.to_json());
  old.erase("fused_kernels");
  EXPECT_FALSE(CriticConfig::from_json(old.dump()).fused_kernels);
}

}  // namespace
}  // namespace pace

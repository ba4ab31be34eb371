// The frozen visual feature encoder (nn/visual_features.h): it learns to reconstruct rendered
// frames, is deterministic for a seed, survives a checkpoint round trip bit for bit, adds
// obs/features to a store atomically, and refuses frames or checkpoints that do not fit with
// one line, writing nothing. Also the CLI: `pace encoder train`, `pace data features`, and a
// critic refusing features of another width.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/error.h"
#include "data/episode_store.h"
#include "nn/torch_runtime.h"
#include "nn/visual_features.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace fs = std::filesystem;
using namespace pace;
using pace::testing_support::run_command;

namespace {

const std::string kPace = PACE_BINARY;

class VisualFeatures : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = testing_support::scratch_dir("visual_features");
    // Real rendered frames at 16 px: two tasks, two noisy-expert episodes each.
    auto r = run_command(kPace +
                         " sim collect --tasks 0,3 --episodes 2 --noise 0.3 --seed 3 --obs state+rgb "
                         "--image-size 16 --threads 1 --out " +
                         (dir_ / "frames.h5").string());
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static nn::VisualFeatureConfig small() {
    nn::VisualFeatureConfig c;
    c.feature_dim = 8;
    c.channels = 8;
    c.steps = 120;
    c.batch_size = 32;
    c.lr = 3e-3;
    c.frame_stride = 1;
    c.seed = 5;
    return c;
  }
  static fs::path dir_;
};
fs::path VisualFeatures::dir_;

TEST_F(VisualFeatures, LearnsToReconstructRenderedFrames) {
  nn::VisualFeatureTrainSummary s;
  nn::VisualFeatureEncoder::train({(dir_ / "frames.h5").string()}, small(), false, &s);
  EXPECT_EQ(s.image_size, 16);
  EXPECT_GT(s.frames, 100);
  // The first batch is reconstructed by an untrained network (sigmoid ~0.5 everywhere).
  EXPECT_LT(s.final_loss, 0.5 * s.first_loss) << s.first_loss << " -> " << s.final_loss;
  EXPECT_TRUE(std::isnan(s.held_out_loss));  // 4 episodes: none is the 10th, nothing held out
}

TEST_F(VisualFeatures, DeterministicForASeedAndExactThroughACheckpoint) {
  const std::string store = (dir_ / "frames.h5").string();
  auto a = nn::VisualFeatureEncoder::train({store}, small(), false);
  auto b = nn::VisualFeatureEncoder::train({store}, small(), false);
  auto other = small();
  other.seed = 6;
  auto c = nn::VisualFeatureEncoder::train({store}, other, false);
  EpisodeReader reader(store);
  const Episode e = reader.read(reader.episodes().front().name);
  const NdArray<uint8_t>& frames = e.image_obs.at(kObsAgentviewRgb);
  const NdArray<float> fa = a.encode(frames), fb = b.encode(frames), fc = c.encode(frames);
  EXPECT_EQ(fa.shape, (std::vector<int64_t>{frames.rows(), 8}));
  EXPECT_EQ(fa.values, fb.values);
  EXPECT_NE(fa.values, fc.values);
  const std::string path = (dir_ / "enc.pt").string();
  a.save(path);
  const auto loaded = nn::VisualFeatureEncoder::load(path);
  EXPECT_EQ(loaded.image_size(), 16);
  EXPECT_EQ(loaded.config().feature_dim, 8);
  EXPECT_EQ(loaded.encode(frames).values, fa.values);
  // Batching inside encode() does not change a frame's features: frame 3 alone equals row 3.
  NdArray<uint8_t> one({1, 16, 16, 3});
  std::copy(frames.row(3), frames.row(3) + frames.row_size(), one.values.begin());
  const NdArray<float> f3 = a.encode(one);
  for (int j = 0; j < 8; ++j) EXPECT_NEAR(f3.at(0, j), fa.at(3, j), 1e-5);
}

// threads = 2 (issue 14): training runs in-process shards of every batch, deterministic for a
// seed and the one-thread encoder up to float summation order (after a few steps: Adam
// amplifies rounding over many); encode() gives the same bits at 1 and 2 threads.
TEST_F(VisualFeatures, TwoThreadsTrainTheOneThreadEncoderAndEncodeTheSameBits) {
  const std::string store = (dir_ / "frames.h5").string();
  EpisodeReader reader(store);
  const Episode e = reader.read(reader.episodes().front().name);
  const NdArray<uint8_t>& frames = e.image_obs.at(kObsAgentviewRgb);
  ASSERT_GT(frames.rows(), 64);  // several encode() chunks
  auto config = small();
  config.steps = 3;
  const auto one = nn::VisualFeatureEncoder::train({store}, config, false);
  config.threads = 2;
  const auto two = nn::VisualFeatureEncoder::train({store}, config, false);
  const auto again = nn::VisualFeatureEncoder::train({store}, config, false);
  const int saved = torch_threads();
  set_torch_threads(1);
  const NdArray<float> f1 = one.encode(frames), f2 = two.encode(frames), f2_again = again.encode(frames);
  set_torch_threads(2);
  EXPECT_EQ(one.encode(frames).values, f1.values);
  set_torch_threads(saved);
  EXPECT_EQ(f2.values, f2_again.values);
  double worst = 0.0, scale = 0.0;
  for (size_t i = 0; i < f1.values.size(); ++i) {
    worst = std::max(worst, static_cast<double>(std::abs(f1.values[i] - f2.values[i])));
    scale = std::max(scale, static_cast<double>(std::abs(f1.values[i])));
  }
  EXPECT_GT(scale, 1e-2);
  EXPECT_LT(worst, 1e-4 * scale);
  // Not vacuous: one step fewer moves the features far more.
  config.steps = 2;
  const NdArray<float> fewer = nn::VisualFeatureEncoder::train({store}, config, false).encode(frames);
  double moved = 0.0;
  for (size_t i = 0; i < f1.values.size(); ++i)
    moved = std::max(moved, static_cast<double>(std::abs(f1.values[i] - fewer.values[i])));
  EXPECT_GT(moved, 100 * worst);
}

TEST_F(VisualFeatures, AddsFeaturesToEveryEpisodeAndCanDropTheFrames) {
  const std::string store = (dir_ / "frames.h5").string(), out = (dir_ / "with_features.h5").string();
  auto enc = nn::VisualFeatureEncoder::train({store}, small(), false);
  nn::FeatureStoreSummary s = nn::add_visual_features(enc, store, out, /*keep_images=*/false);
  EpisodeReader in(store), written(out);
  ASSERT_EQ(written.episodes().size(), in.episodes().size());
  EXPECT_EQ(s.episodes, 4);
  for (const auto& info : in.episodes()) {
    const Episode a = in.read(info.name), b = written.read(info.name);
    ASSERT_TRUE(b.float_obs.count(kObsFeatures)) << info.name;
    EXPECT_EQ(b.float_obs.at(kObsFeatures).values, enc.encode(a.image_obs.at(kObsAgentviewRgb)).values);
    EXPECT_TRUE(b.image_obs.empty()) << info.name;
    EXPECT_EQ(b.float_obs.at(kObsState).values, a.float_obs.at(kObsState).values);
    EXPECT_EQ(b.actions.values, a.actions.values);
    EXPECT_EQ(b.phase, a.phase);
    EXPECT_EQ(b.info.success, a.info.success);
  }
  // In place, keeping the frames.
  fs::copy_file(store, dir_ / "inplace.h5", fs::copy_options::overwrite_existing);
  nn::add_visual_features(enc, (dir_ / "inplace.h5").string(), (dir_ / "inplace.h5").string(), true);
  EpisodeReader inplace((dir_ / "inplace.h5").string());
  const Episode e = inplace.read(inplace.episodes().front().name);
  EXPECT_TRUE(e.float_obs.count(kObsFeatures));
  EXPECT_TRUE(e.image_obs.count(kObsAgentviewRgb));
}

TEST_F(VisualFeatures, FramesThatDoNotFitAreRefusedNamingTheEpisodeAndNothingIsWritten) {
  auto enc = nn::VisualFeatureEncoder::train({(dir_ / "frames.h5").string()}, small(), false);
  NdArray<uint8_t> wrong({2, 24, 24, 3});
  try {
    enc.encode(wrong, {"x.h5", "demo_0", "obs/agentview_rgb"});
    ADD_FAILURE() << "24 px frames were encoded by a 16 px encoder";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("demo_0"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("16"), std::string::npos) << e.what();
  }
  // A store whose second episode has no camera: the error names it and no output appears.
  const fs::path mixed = dir_ / "mixed.h5", out = dir_ / "mixed_out.h5";
  Dataset d;
  d.episodes.push_back(testing_support::make_episode(10, 1, true, 16));
  d.episodes.push_back(testing_support::make_episode(10, 2, false, 0));
  save_dataset(mixed.string(), d);
  try {
    nn::add_visual_features(enc, mixed.string(), out.string(), true);
    ADD_FAILURE() << "an episode without the camera was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("demo_1"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(out));
}

TEST_F(VisualFeatures, CliTrainsAddsAndRefusesAnEncoderOfAnotherImageSize) {
  const std::string frames = (dir_ / "frames.h5").string();
  const fs::path enc = dir_ / "cli_enc.pt", out = dir_ / "cli_out.h5";
  auto r = run_command(kPace + " encoder train --data " + frames + " --steps 20 --json --out " + enc.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("\"image_size\":16"), std::string::npos) << r.output;
  r = run_command(kPace + " data features --encoder " + enc.string() + " --data " + frames + " --drop-images --out " +
                  out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_command(kPace + " data validate " + out.string());
  EXPECT_EQ(r.exit_code, 0) << r.output;
  // 32 px frames and a 16 px encoder: one line naming the episode, exit 1, nothing written.
  const fs::path big = dir_ / "big.h5", big_out = dir_ / "big_out.h5";
  r = run_command(kPace + " sim collect --tasks 0 --episodes 1 --obs rgb --image-size 32 --out " + big.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_command(kPace + " data features --encoder " + enc.string() + " --data " + big.string() + " --out " +
                  big_out.string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("demo_0"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("do not fit the visual encoder"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(big_out));
  // Not an encoder checkpoint at all.
  r = run_command(kPace + " data features --encoder " + frames + " --data " + frames + " --out " + big_out.string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_FALSE(fs::exists(big_out));
}

TEST_F(VisualFeatures, ACriticRefusesFeaturesOfAnotherWidthAtEvaluation) {
  const std::string frames = (dir_ / "frames.h5").string();
  const fs::path narrow = dir_ / "narrow.pt", wide = dir_ / "wide.pt";
  ASSERT_EQ(run_command(kPace + " encoder train --data " + frames + " --steps 5 --out " + narrow.string()).exit_code,
            0);
  std::ofstream(dir_ / "wide.toml") << "[features]\nfeature_dim = 12\n";
  ASSERT_EQ(run_command(kPace + " encoder train --data " + frames + " --steps 5 --config " +
                        (dir_ / "wide.toml").string() + " --out " + wide.string())
                .exit_code,
            0);
  const fs::path a = dir_ / "f8.h5", b = dir_ / "f12.h5", critic = dir_ / "critic.pt";
  ASSERT_EQ(
      run_command(kPace + " data features --encoder " + narrow.string() + " --data " + frames + " --out " + a.string())
          .exit_code,
      0);
  ASSERT_EQ(
      run_command(kPace + " data features --encoder " + wide.string() + " --data " + frames + " --out " + b.string())
          .exit_code,
      0);
  std::ofstream(dir_ / "critic.toml") << "[critic]\nobs_keys = [\"features\", \"proprio\"]\nstage1_epochs = 1\n"
                                         "stage2_epochs = 1\nframe_dim = 8\nmotion_dim = 8\nhidden_dim = 8\n"
                                         "base_hidden = 8\ncorrection_hidden = 8\nwindow_radius = 2\n";
  auto r = run_command(kPace + " critic train --data " + a.string() + " --config " + (dir_ / "critic.toml").string() +
                       " --out " + critic.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_command(kPace + " critic eval --critic " + critic.string() + " --data " + b.string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("features"), std::string::npos) << r.output;
  const fs::path labels = dir_ / "labels.h5";
  r = run_command(kPace + " credit label --critic " + critic.string() + " --data " + b.string() + " --out " +
                  labels.string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_FALSE(fs::exists(labels));
}

}  // namespace

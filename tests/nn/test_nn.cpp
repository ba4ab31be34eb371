// src/nn: MLP, sinusoidal embedding, instruction hashing, observation layout and encoder,
// checkpoints.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "nn/checkpoint.h"
#include "nn/mlp.h"
#include "nn/observation_encoder.h"
#include "nn/observation_layout.h"
#include "support/synthetic_episode.h"

namespace pace::nn {
namespace {

ObservationLayout state_image_layout() {
  ObservationLayout layout;
  layout.keys = {{"agentview_rgb", {16, 16, 3}, true}, {"features", {6}, false}, {"state", {5}, false}};
  layout.instruction = true;
  return layout;
}

ObsBatch random_batch(const ObservationLayout& layout, int64_t n, int64_t max_words) {
  ObsBatch b;
  for (const auto& k : layout.keys) {
    std::vector<int64_t> shape{n};
    shape.insert(shape.end(), k.shape.begin(), k.shape.end());
    b.obs[k.key] = k.is_image ? torch::randint(0, 256, shape, torch::kUInt8) : torch::randn(shape);
  }
  b.instruction_words = torch::randint(1, 100, {n, max_words}, torch::kInt64);
  return b;
}

TEST(Mlp, ShapesAndZeroInit) {
  torch::manual_seed(0);
  Mlp mlp(7, std::vector<int64_t>{16, 16}, 3, true);
  torch::Tensor y = mlp->forward(torch::randn({5, 7}));
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{5, 3}));
  mlp->zero_init_output();
  EXPECT_EQ(mlp->forward(torch::randn({4, 7})).abs().max().item<float>(), 0.0f);
  EXPECT_THROW(Mlp(0, std::vector<int64_t>{}, 3), Error);
}

TEST(Sinusoidal, ClosedForm) {
  torch::Tensor e = sinusoidal_embedding(torch::tensor({0.0f, 2.0f}), 8, 10000.0);
  ASSERT_EQ(e.sizes(), (std::vector<int64_t>{2, 8}));
  // Position 0: sines 0, cosines 1.
  for (int j = 0; j < 4; ++j) {
    EXPECT_FLOAT_EQ(e[0][j].item<float>(), 0.0f);
    EXPECT_FLOAT_EQ(e[0][4 + j].item<float>(), 1.0f);
  }
  // Position 2, frequency index 1: 10000^(-1/4) = 0.1.
  EXPECT_NEAR(e[1][1].item<float>(), std::sin(2.0 * 0.1), 1e-6);
  EXPECT_NEAR(e[1][5].item<float>(), std::cos(2.0 * 0.1), 1e-6);
  EXPECT_THROW(sinusoidal_embedding(torch::zeros({1}), 7), Error);
}

TEST(InstructionWords, HashedCaseInsensitivePadded) {
  auto a = instruction_word_ids("Put the red block", 1024, 6);
  auto b = instruction_word_ids("put THE red, block!", 1024, 6);
  EXPECT_EQ(a, b);
  ASSERT_EQ(a.size(), 6u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_GE(a[i], 1);
    EXPECT_LE(a[i], 1024);
  }
  EXPECT_EQ(a[4], 0);
  EXPECT_EQ(a[5], 0);
  EXPECT_NE(a[0], a[1]);
  auto t = instruction_word_ids("one two three four", 1024, 2);  // truncated
  EXPECT_EQ(t,
            (std::vector<int64_t>{instruction_word_ids("one", 1024, 1)[0], instruction_word_ids("two", 1024, 1)[0]}));
}

TEST(ObservationLayout, ChooseCheckAndJson) {
  std::vector<ObsKeyInfo> available = {
      {"state", {5}, false}, {"proprio", {4}, false}, {"agentview_rgb", {8, 8, 3}, true}};
  ObservationLayout all = choose_observation_layout(available, {}, true, {"f.h5", "", ""});
  EXPECT_EQ(all.key_names(), (std::vector<std::string>{"agentview_rgb", "proprio", "state"}));
  ObservationLayout some = choose_observation_layout(available, {"state"}, false, {});
  EXPECT_EQ(some.key_names(), (std::vector<std::string>{"state"}));
  try {
    choose_observation_layout(available, {"features"}, true, {"f.h5", "demo_0", ""});
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.context().key, "obs/features");
    EXPECT_EQ(e.context().file, "f.h5");
  }
  ObservationLayout back = ObservationLayout::from_json(all.to_json());
  EXPECT_EQ(back.key_names(), all.key_names());
  EXPECT_EQ(back.at("agentview_rgb").shape, (std::vector<int64_t>{8, 8, 3}));
  EXPECT_TRUE(back.at("agentview_rgb").is_image);
  EXPECT_NO_THROW(check_observation_layout(some, available, {}));
  std::vector<ObsKeyInfo> wrong = {{"state", {6}, false}};
  EXPECT_THROW(check_observation_layout(some, wrong, {}), Error);
  EXPECT_THROW(check_observation_layout(some, {{"proprio", {4}, false}}, {}), Error);
}

TEST(ObservationEncoder, ShapesAndInstructionPadding) {
  torch::manual_seed(1);
  ObservationEncoderOptions o;
  o.layout = state_image_layout();
  o.out_dim = 24;
  o.max_words = 5;
  ObservationEncoder enc(o);
  ObsBatch b = random_batch(o.layout, 3, 5);
  torch::Tensor f = enc->forward(b);
  EXPECT_EQ(f.sizes(), (std::vector<int64_t>{3, 24}));
  // Padding words (id 0) do not count: mean over the words present.
  ObsBatch one = random_batch(o.layout, 1, 5);
  one.instruction_words = torch::tensor({{5, 9, 0, 0, 0}}, torch::kInt64);
  ObsBatch two = one;
  two.instruction_words = torch::tensor({{5, 9, 9, 5, 0}}, torch::kInt64);  // same mean
  EXPECT_TRUE(torch::allclose(enc->forward(one), enc->forward(two), 1e-5, 1e-6));
  ObsBatch missing = b;
  missing.obs.erase("state");
  EXPECT_THROW(enc->forward(missing), Error);
}

TEST(ObservationEncoder, NormalizationIsFittedAndStored) {
  ObservationEncoderOptions o;
  o.layout.keys = {{"state", {2}, false}};
  o.layout.instruction = false;
  ObservationEncoder enc(o);
  torch::Tensor x = torch::stack({torch::tensor({1.0f, 5.0f}), torch::tensor({3.0f, 5.0f})});
  enc->fit_normalization({{"state", x}});
  auto buffers = enc->named_buffers();
  EXPECT_FLOAT_EQ(buffers["obs_state_mean"][0].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(buffers["obs_state_mean"][1].item<float>(), 5.0f);
  EXPECT_NEAR(buffers["obs_state_inv_std"][0].item<float>(), 1.0 / std::sqrt(2.0), 1e-6);
  // A constant dimension gets the floor scale 1e-2, not a division by zero.
  EXPECT_NEAR(buffers["obs_state_inv_std"][1].item<float>(), 100.0f, 1e-3);
}

// Regression: the hand quaternion's x/y/z under an expert that keeps the hand upright vary by
// ~1e-6 in the demonstrations. Standardised by that std, the ~1e-3 drift of a rollout was a
// z-score of ~1000 and the SFT policy never left phase 0 (0/10 on stove_pot); the scale floor
// keeps such a drift an ordinary input.
TEST(ObservationEncoder, NearConstantDimensionDoesNotAmplifyDrift) {
  ObservationEncoderOptions o;
  o.layout.keys = {{"state", {2}, false}};
  o.layout.instruction = false;
  ObservationEncoder enc(o);
  torch::manual_seed(4);
  torch::Tensor x = torch::stack({torch::randn({200}) * 0.05, torch::randn({200}) * 2e-6}, 1);  // [200, 2]
  enc->fit_normalization({{"state", x}});
  auto buffers = enc->named_buffers();
  const torch::Tensor mean = buffers["obs_state_mean"];
  const torch::Tensor inv_std = buffers["obs_state_inv_std"];
  // The moving dimension is standardised by its own std; the near-still one by the floor.
  EXPECT_NEAR(inv_std[0].item<float>(), 1.0 / x.select(1, 0).std().item<float>(), 1e-3);
  EXPECT_NEAR(inv_std[1].item<float>(), 100.0f, 1e-3);
  // So a 1e-3 drift of the near-still dimension is a standardised input of 0.1, not ~500.
  torch::Tensor drifted = (mean + torch::tensor({0.0f, 1e-3f}) - mean) * inv_std;
  EXPECT_LT(drifted[1].abs().item<float>(), 0.2f);
}

TEST(Checkpoint, RoundTripAndMismatches) {
  auto dir = testing_support::scratch_dir("nn_ckpt");
  const std::string path = (dir / "enc.pt").string();
  torch::manual_seed(2);
  ObservationEncoderOptions o;
  o.layout = state_image_layout();
  ObservationEncoder a(o);
  a->fit_normalization({{"state", torch::randn({10, 5})}, {"features", torch::randn({10, 6})}});
  save_checkpoint(path, *a, R"({"kind":"test"})");
  EXPECT_EQ(read_checkpoint_config(path), R"({"kind":"test"})");
  torch::manual_seed(3);
  ObservationEncoder b(o);
  load_checkpoint_weights(path, *b);
  ObsBatch batch = random_batch(o.layout, 4, o.max_words);
  EXPECT_TRUE(torch::equal(a->forward(batch), b->forward(batch)));

  // A model of another shape is refused, naming the tensor.
  ObservationEncoderOptions other = o;
  other.layout.keys[2].shape = {7};
  ObservationEncoder c(other);
  try {
    load_checkpoint_weights(path, *c);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.context().file, path);
    EXPECT_NE(e.context().key.find("obs_state"), std::string::npos);
  }
  // A model with fewer tensors: the extra stored tensor is an error too.
  ObservationEncoderOptions fewer = o;
  fewer.layout.instruction = false;
  ObservationEncoder d(fewer);
  EXPECT_THROW(load_checkpoint_weights(path, *d), Error);
  EXPECT_THROW(read_checkpoint_config((dir / "absent.pt").string()), Error);
  {
    std::ofstream junk(dir / "junk.pt");
    junk << "not a checkpoint";
  }
  EXPECT_THROW(read_checkpoint_config((dir / "junk.pt").string()), Error);
  // No temporary file is left behind.
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir))
    files += entry.path().string().find(".tmp") == std::string::npos ? 1 : 100;
  EXPECT_EQ(files, 2);
  std::filesystem::remove_all(dir);
}

TEST(Checkpoint, ChangedBytesInTheWeightsAreAChecksumMismatch) {
  auto dir = testing_support::scratch_dir("nn_ckpt_digest");
  const std::string path = (dir / "linear.pt").string();
  torch::nn::Linear linear(16, 16);
  {
    torch::NoGradGuard no_grad;
    linear->weight.fill_(0.8125f);  // a pattern findable in the file
  }
  save_checkpoint(path, *linear, R"({"kind":"test"})");
  torch::nn::Linear back(16, 16);
  load_checkpoint_weights(path, *back);
  EXPECT_TRUE(torch::equal(back->weight, linear->weight));

  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const float value = 0.8125f;
  std::string pattern;
  for (int i = 0; i < 8; ++i) pattern.append(reinterpret_cast<const char*>(&value), sizeof value);
  const size_t at = bytes.find(pattern);
  ASSERT_NE(at, std::string::npos);
  bytes[at + 2] = static_cast<char>(bytes[at + 2] ^ 0x01);  // 0.8125 -> 0.8164: still a plausible weight
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
  for (int which = 0; which < 2; ++which) {
    try {
      if (which == 0) read_checkpoint_config(path);
      if (which == 1) load_checkpoint_weights(path, *back);
      FAIL() << "a changed weight was loaded";
    } catch (const Error& e) {
      EXPECT_EQ(e.context().file, path);
      EXPECT_NE(e.message().find("checksum mismatch"), std::string::npos) << e.what();
    }
  }
  std::filesystem::remove_all(dir);
}

TEST(Checkpoint, ACheckpointWithoutADigestStillLoads) {
  // Written as checkpoints were before the digest existed.
  auto dir = testing_support::scratch_dir("nn_ckpt_old");
  const std::string path = (dir / "old.pt").string();
  torch::nn::Linear linear(3, 2);
  torch::serialize::OutputArchive archive;
  archive.write("pace_config", c10::IValue(std::string(R"({"kind":"old"})")));
  for (const auto& item : linear->named_parameters(true)) archive.write("t:" + item.key(), item.value().detach());
  archive.save_to(path);
  EXPECT_EQ(read_checkpoint_config(path), R"({"kind":"old"})");
  torch::nn::Linear back(3, 2);
  load_checkpoint_weights(path, *back);
  EXPECT_TRUE(torch::equal(back->bias, linear->bias));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace pace::nn

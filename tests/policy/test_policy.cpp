// Policy::train applies the learning-rate schedule and the weight average it is configured
// with: observed through the trained weights, checked against what the schedule and the
// recurrence say they must be.
#include "policy/policy.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "data/labels_store.h"
#include "nn/checkpoint.h"
#include "policy/flow_policy.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;

class PolicyTraining : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("pace_policy_train_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    for (int i = 0; i < 3; ++i) {
      Episode e = testing_support::make_episode(30, i, true);
      e.info.name = "demo_" + std::to_string(i);
      data_.episodes.push_back(std::move(e));
    }
  }
  void TearDown() override { fs::remove_all(dir_); }

  PolicyConfig config(int steps) const {
    PolicyConfig c;
    c.objective = PolicyObjective::kSft;
    c.encoder.obs_keys = {"state", "proprio"};
    c.encoder.instruction = false;
    c.obs_dim = 16;
    c.encoder.vector_hidden = 16;
    c.hidden = {32};
    c.chunk_len = 4;
    c.execute_steps = 2;
    c.flow_steps = 2;
    c.batch_size = 16;
    c.lr = 1e-2;
    c.steps = steps;
    c.seed = 3;
    c.threads = 1;
    return c;
  }

  // The trained weights, read back from a checkpoint into a model of the same layout.
  std::vector<torch::Tensor> weights(const PolicyConfig& c, const std::string& name) {
    const Policy policy = Policy::train(data_, policy_train_request(c, "demos.h5"));
    const std::string path = (dir_ / (name + ".pt")).string();
    policy.save(path);
    FlowPolicy model(c, policy.layout());
    nn::load_checkpoint_weights(path, *model);
    layout_ = policy.layout();
    return model->trainable_parameters();
  }

  static bool same(const std::vector<torch::Tensor>& a, const std::vector<torch::Tensor>& b) {
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i) {
      if (!torch::equal(a[i], b[i])) return false;
    }
    return true;
  }

  fs::path dir_;
  Dataset data_;
  nn::ObservationLayout layout_;
};

TEST_F(PolicyTraining, TheCosineReachesTheOptimiser) {
  // A cosine down to 0 over 2 steps runs step 1 at lr and step 2 at 0, so it must leave
  // exactly the weights of one constant-rate step (AdamW's decay is scaled by lr too);
  // two constant-rate steps must not.
  PolicyConfig constant = config(1);
  constant.lr_schedule = nn::LrSchedule::kConstant;
  PolicyConfig cosine = config(2);
  cosine.lr_schedule = nn::LrSchedule::kCosine;
  cosine.lr_min_ratio = 0.0;
  PolicyConfig constant_two = config(2);
  constant_two.lr_schedule = nn::LrSchedule::kConstant;
  const auto one_step = weights(constant, "constant1");
  EXPECT_TRUE(same(weights(cosine, "cosine2"), one_step));
  EXPECT_FALSE(same(weights(constant_two, "constant2"), one_step));
}

TEST_F(PolicyTraining, TheWeightAverageIsWhatTheRecurrenceGives) {
  // One step with decay 0.9: d = min(0.9, 2 / 11), so the kept weights are
  // d * initial + (1 - d) * after-one-step.
  PolicyConfig plain = config(1);
  plain.lr_schedule = nn::LrSchedule::kConstant;
  PolicyConfig averaged = plain;
  averaged.ema_decay = 0.9;
  const auto stepped = weights(plain, "plain");
  const auto kept = weights(averaged, "averaged");
  torch::manual_seed(static_cast<uint64_t>(plain.seed));  // how Policy::train initialises
  FlowPolicy initial(plain, layout_);
  const auto start = initial->trainable_parameters();
  ASSERT_EQ(kept.size(), start.size());
  const double d = 2.0 / 11.0;
  bool moved = false;
  for (size_t i = 0; i < kept.size(); ++i) {
    EXPECT_TRUE(torch::allclose(kept[i], d * start[i] + (1.0 - d) * stepped[i], 1e-5, 1e-6)) << i;
    moved = moved || !torch::equal(stepped[i], start[i]);
  }
  EXPECT_TRUE(moved);  // the step changed something, so the average is not trivially equal
}

// [policy] demo_fraction reaches the batches: on a set of demonstrations and a rollout it
// changes what is trained, on demonstrations alone (round 0) it changes nothing.
TEST_F(PolicyTraining, TheDemoShareReachesTheBatches) {
  PolicyConfig uniform = config(3), mixed = config(3);
  mixed.demo_fraction = 0.5;
  const auto demos_uniform = weights(uniform, "demos_uniform");
  EXPECT_TRUE(same(demos_uniform, weights(mixed, "demos_mixed")));
  data_.episodes[2].info.source = EpisodeSource::kRollout;
  EXPECT_FALSE(same(weights(uniform, "set_uniform"), weights(mixed, "set_mixed")));
}

// Labels with a given number of negative and positive frames (the rest none), in frame order.
LabelsFile labels_with(const Dataset& data, int64_t positives, int64_t negatives) {
  LabelsFile labels;
  for (const Episode& e : data.episodes) {
    std::vector<int16_t> c(static_cast<size_t>(e.length()), 0);
    for (int16_t& v : c) {
      if (positives > 0) {
        v = 1;
        --positives;
      } else if (negatives > 0) {
        v = 2;
        --negatives;
      }
    }
    labels.episodes[e.info.name].ints["condition"] = c;
  }
  return labels;
}

// A branch with (almost) no frames is never trained: FACD with 1 negative frame of 90 falls
// back to PR-CFG, PR-CFG with no positive to SFT, each said in the summary; enough frames keep
// the objective asked for.
TEST_F(PolicyTraining, AThinBranchFallsBackInsteadOfBeingTrained) {
  auto train = [&](PolicyObjective objective, const LabelsFile& labels, PolicyTrainSummary& summary) {
    PolicyConfig c = config(2);
    c.objective = objective;
    c.min_branch_fraction = 0.05;  // 90 frames: a branch needs 5
    return Policy::train(data_, policy_train_request(c, "demos.h5", "labels.h5"), &labels, nullptr, &summary);
  };
  PolicyTrainSummary s;
  const Policy facd = train(PolicyObjective::kFacd, labels_with(data_, 40, 1), s);
  EXPECT_EQ(facd.config().objective, PolicyObjective::kPrcfg);
  EXPECT_FALSE(facd.trained().negative);
  EXPECT_NE(s.fallback.find("facd -> prcfg"), std::string::npos) << s.fallback;
  const Policy prcfg = train(PolicyObjective::kPrcfg, labels_with(data_, 0, 30), s);
  EXPECT_EQ(prcfg.config().objective, PolicyObjective::kSft);
  EXPECT_FALSE(prcfg.trained().positive);
  EXPECT_NE(s.fallback.find("prcfg -> sft"), std::string::npos) << s.fallback;
  const Policy kept = train(PolicyObjective::kFacd, labels_with(data_, 30, 30), s);
  EXPECT_EQ(kept.config().objective, PolicyObjective::kFacd);
  EXPECT_TRUE(kept.trained().negative);
  EXPECT_TRUE(s.fallback.empty()) << s.fallback;
}

// [policy] unconditional_first_steps: PR-CFG's first steps train the unconditional term alone,
// so their loss is that term's mean; after them the positive terms add theirs.
TEST_F(PolicyTraining, TheUnconditionalTermTrainsAloneForItsFirstSteps) {
  PolicyConfig c = config(6);
  c.objective = PolicyObjective::kPrcfg;
  c.unconditional_first_steps = 3;
  const LabelsFile labels = labels_with(data_, 60, 0);
  PolicyTrainRequest request = policy_train_request(c, "demos.h5", "labels.h5");
  request.log_every = 1;
  PolicyTrainSummary s;
  Policy::train(data_, request, &labels, nullptr, &s);
  ASSERT_EQ(s.log.size(), 6u);
  for (const PolicyTrainLog& l : s.log) {
    ASSERT_TRUE(std::isfinite(l.conditional)) << "step " << l.step;  // positive terms in every batch
    if (l.step <= 3) {
      EXPECT_NEAR(l.loss, l.unconditional, 1e-5 * l.loss) << "step " << l.step;
    } else {
      EXPECT_GT(l.loss, l.unconditional * (1.0 + 1e-3)) << "step " << l.step;
    }
  }
}

// [policy] unconditional_batch through the trainer: the own rows reach the in-process shards
// as they reach one thread (the same weights up to float summation order), and they change
// what is trained.
TEST_F(PolicyTraining, AnOwnUnconditionalBatchTrainsTheSameOnEveryShardCount) {
  data_.episodes[2].info.source = EpisodeSource::kRollout;
  data_.episodes[2].info.success = false;
  const LabelsFile labels = labels_with(data_, 20, 20);
  auto trained = [&](int own, int threads) {
    PolicyConfig c = config(3);
    c.objective = PolicyObjective::kFacd;
    c.unconditional_set = UnconditionalSet::kSuccesses;
    c.unconditional_batch = own;
    c.threads = threads;
    const Policy p = Policy::train(data_, policy_train_request(c, "demos.h5", "labels.h5"), &labels);
    const std::string path = (dir_ / ("own" + std::to_string(own) + "_" + std::to_string(threads) + ".pt")).string();
    p.save(path);
    FlowPolicy model(c, p.layout());
    nn::load_checkpoint_weights(path, *model);
    return model->trainable_parameters();
  };
  const auto one = trained(8, 1), two = trained(8, 2);
  ASSERT_EQ(one.size(), two.size());
  for (size_t i = 0; i < one.size(); ++i) EXPECT_TRUE(torch::allclose(one[i], two[i], 1e-4, 1e-5)) << i;
  EXPECT_FALSE(same(one, trained(0, 1)));
}

}  // namespace
}  // namespace pace

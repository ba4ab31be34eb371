// The flow policy and its objectives on synthetic problems with known answers: a two-mode
// distribution in one dimension (eq (11)-(12)), credit conditions that select a mode
// (eq (14)-(17)), the batched guided sampler against separate passes, and chunk building.
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.h"
#include "data/episode.h"
#include "policy/flow_policy.h"
#include "policy/objectives.h"
#include "policy/policy_chunks.h"
#include "policy/sharded_objective.h"

namespace pace {
namespace {

constexpr double kModeLeft = -2.0;
constexpr double kModeRight = 2.0;
constexpr double kModeStd = 0.25;

nn::ObservationLayout constant_layout() {
  nn::ObservationLayout layout;
  layout.keys = {{"state", {1}, false}};
  layout.instruction = false;
  return layout;
}

PolicyConfig small_config(PolicyObjective objective) {
  PolicyConfig c;
  c.objective = objective;
  c.chunk_len = 1;
  c.action_dim = 1;
  c.execute_steps = 1;
  c.obs_dim = 16;
  c.encoder.vector_hidden = 16;
  c.encoder.key_embed = 16;
  c.hidden = {128, 128};
  c.flow_steps = 20;
  return c;
}

nn::ObsBatch constant_obs(int64_t n) {
  nn::ObsBatch obs;
  obs.obs["state"] = torch::zeros({n, 1});
  return obs;
}

// A batch of 1-D actions from the right mode with probability p_right, else the left mode;
// condition: right samples get `right_condition`, left ones `left_condition`.
PolicyBatch mixture_batch(FlowPolicy& policy, int64_t n, double p_right, int64_t right_condition,
                          int64_t left_condition, at::Generator& gen) {
  torch::Tensor right = torch::rand({n}, gen) < p_right;
  torch::Tensor x = torch::where(right, torch::full({n}, kModeRight), torch::full({n}, kModeLeft)) +
                    kModeStd * torch::randn({n}, gen, torch::TensorOptions().dtype(torch::kFloat32));
  PolicyBatch b;
  b.obs = constant_obs(n);
  b.actions = policy->normalize_actions(x.reshape({n, 1})).reshape({n, 1, 1});
  b.mask = torch::ones({n, 1});
  b.condition = torch::where(right, torch::full({n}, right_condition, torch::kInt64),
                             torch::full({n}, left_condition, torch::kInt64));
  b.task = torch::zeros({n}, torch::kInt64);
  b.demo = torch::zeros({n}, torch::kBool);
  return b;
}

FlowPolicy train_mixture(PolicyObjective objective, double p_right, int64_t right_condition, int64_t left_condition,
                         int steps, uint64_t seed) {
  torch::manual_seed(seed);
  PolicyConfig config = small_config(objective);
  FlowPolicy policy(config, constant_layout());
  at::Generator gen = at::detail::createCPUGenerator(seed);
  {
    PolicyBatch fit = mixture_batch(policy, 4096, p_right, right_condition, left_condition, gen);
    policy->fit_action_normalization(fit.actions.reshape({-1, 1}));  // still raw: stats start at 0 / 1
  }
  torch::optim::AdamW opt(policy->trainable_parameters(), torch::optim::AdamWOptions(2e-3).weight_decay(1e-4));
  for (int step = 0; step < steps; ++step) {
    PolicyBatch b = mixture_batch(policy, 256, p_right, right_condition, left_condition, gen);
    ObjectiveLoss loss = objective_loss(policy, objective, b, config, gen);
    opt.zero_grad();
    loss.loss.backward();
    opt.step();
  }
  return policy;
}

struct SampleStats {
  double mean = 0.0;
  double right = 0.0;      // fraction of samples nearer the right mode
  double near_mode = 0.0;  // fraction within 0.75 of either mode
};

// Logged to the test's XML/JSON output, so a drift in the margins is visible before a failure.
void record(const std::string& name, const SampleStats& s) {
  ::testing::Test::RecordProperty(name + "_mean", std::to_string(s.mean));
  ::testing::Test::RecordProperty(name + "_right", std::to_string(s.right));
  ::testing::Test::RecordProperty(name + "_near_mode", std::to_string(s.near_mode));
}

SampleStats sample_stats(FlowPolicy& policy, const GuidanceRule& rule, uint64_t seed, int64_t n = 4000) {
  at::Generator gen = at::detail::createCPUGenerator(seed);
  torch::Tensor x = policy->act(constant_obs(n), rule, policy->config().flow_steps, gen).reshape({-1});
  SampleStats s;
  s.mean = x.mean().item<double>();
  s.right = (x > 0).to(torch::kFloat64).mean().item<double>();
  torch::Tensor d = torch::minimum((x - kModeLeft).abs(), (x - kModeRight).abs());
  s.near_mode = (d < 0.75).to(torch::kFloat64).mean().item<double>();
  return s;
}

TEST(FlowPolicy, LearnsATwoModeDistribution) {
  torch::set_num_threads(1);
  // 30% at -2, 70% at +2: mean 0.8.
  FlowPolicy policy = train_mixture(PolicyObjective::kSft, 0.7, 0, 0, 1500, 7);
  SampleStats s = sample_stats(policy, GuidanceRule{}, 11);
  record("sft", s);
  EXPECT_NEAR(s.right, 0.7, 0.06);
  EXPECT_NEAR(s.mean, 0.8, 0.3);
  EXPECT_GT(s.near_mode, 0.85);  // two modes, not one blur around the mean
}

TEST(FlowPolicy, PositiveGuidanceMovesTowardThePositiveMode) {
  torch::set_num_threads(1);
  // PR-CFG, eq (14): the right mode is the positive set, everything is also trained unconditionally.
  FlowPolicy policy = train_mixture(PolicyObjective::kPrcfg, 0.5, kBranchPositive, kBranchNone, 1500, 3);
  SampleStats unguided = sample_stats(policy, GuidanceRule{}, 5);
  GuidanceRule rule;
  rule.kind = GuidanceKind::kPositive;
  rule.eta = 1.5;
  SampleStats guided = sample_stats(policy, rule, 5);
  record("unguided", unguided);
  record("guided", guided);
  EXPECT_NEAR(unguided.right, 0.5, 0.08);
  EXPECT_GT(guided.right, 0.9);
  EXPECT_GT(guided.mean, unguided.mean + 1.0);
}

TEST(FlowPolicy, FacdNegativeTermMovesAwayFromTheNegativeMode) {
  torch::set_num_threads(1);
  // FACD, eq (16): right mode positive, left mode negative, conditions dropped with p = 0.3.
  FlowPolicy policy = train_mixture(PolicyObjective::kFacd, 0.5, kBranchPositive, kBranchNegative, 1500, 4);
  SampleStats unguided = sample_stats(policy, GuidanceRule{}, 9);
  GuidanceRule repel;  // eq (17) with the positive term off: only the repulsion from negative
  repel.kind = GuidanceKind::kFacd;
  repel.eta_plus = 0.0;
  repel.eta_minus = 1.0;
  SampleStats repelled = sample_stats(policy, repel, 9);
  GuidanceRule both;
  both.kind = GuidanceKind::kFacd;
  both.eta_plus = 1.0;
  both.eta_minus = 0.5;
  SampleStats attracted = sample_stats(policy, both, 9);
  record("unguided", unguided);
  record("repelled", repelled);
  record("attracted", attracted);
  EXPECT_NEAR(unguided.right, 0.5, 0.08);
  EXPECT_LT(1.0 - repelled.right, (1.0 - unguided.right) - 0.25);  // far less mass at the negative mode
  EXPECT_GT(repelled.mean, unguided.mean + 0.8);
  EXPECT_GT(attracted.right, 0.9);
}

// A 5-D `state` observation alone, and f(o) of n random states under it.
nn::ObservationLayout state_layout() {
  nn::ObservationLayout layout;
  layout.keys = {{"state", {5}, false}};
  layout.instruction = false;
  return layout;
}

torch::Tensor encoded_states(FlowPolicy& policy, int64_t n) {
  nn::ObsBatch obs;
  obs.obs["state"] = torch::randn({n, 5});
  return policy->encode(obs);
}

TEST(FlowPolicy, BatchedGuidanceEqualsSeparatePasses) {
  torch::set_num_threads(1);
  torch::manual_seed(1);
  PolicyConfig config;  // the default 10 x 7 chunk
  FlowPolicy policy(config, state_layout());
  const int64_t n = 6;
  torch::NoGradGuard no_grad;
  torch::Tensor f = encoded_states(policy, n);
  torch::Tensor a = torch::randn({n, config.chunk_len, config.action_dim});
  torch::Tensor tau = torch::rand({n});
  auto branch = [&](int64_t g, const torch::Tensor& x, const torch::Tensor& t) {
    return policy->velocity(f, x, t, torch::full({n}, g, torch::kInt64));
  };
  GuidanceRule facd;
  facd.kind = GuidanceKind::kFacd;
  facd.eta_plus = 1.3;
  facd.eta_minus = 0.7;
  torch::Tensor u = branch(kBranchNone, a, tau), p = branch(kBranchPositive, a, tau),
                g = branch(kBranchNegative, a, tau);
  EXPECT_TRUE(torch::allclose(policy->guided_velocity(f, a, tau, facd), u + 1.3 * (p - u) - 0.7 * (g - u), 1e-5, 1e-5));
  GuidanceRule pos;
  pos.kind = GuidanceKind::kPositive;
  pos.eta = 2.0;
  EXPECT_TRUE(torch::allclose(policy->guided_velocity(f, a, tau, pos), u + 2.0 * (p - u), 1e-5, 1e-5));
  EXPECT_TRUE(torch::allclose(policy->guided_velocity(f, a, tau, GuidanceRule{}), u, 1e-6, 1e-6));
  // The whole sampler: K Euler steps of the batched rule against K steps of separate passes.
  torch::Tensor noise = torch::randn({n, config.chunk_len, config.action_dim});
  torch::Tensor batched = policy->sample_from_noise(f, noise, facd, 10);
  torch::Tensor x = noise.clone();
  for (int k = 0; k < 10; ++k) {
    torch::Tensor t = torch::full({n}, k / 10.0);
    torch::Tensor vu = branch(kBranchNone, x, t), vp = branch(kBranchPositive, x, t),
                  vn = branch(kBranchNegative, x, t);
    x = x + 0.1 * (vu + 1.3 * (vp - vu) - 0.7 * (vn - vu));
  }
  EXPECT_TRUE(torch::allclose(batched, x, 1e-4, 1e-5));
  EXPECT_GT((batched - noise).abs().max().item<double>(), 1e-3);  // it did integrate something
}

// The sampler mixes the branches in the head's last hidden layer and reuses the first layer's
// observation, time and condition terms (flow_policy.cpp); against the textbook Euler loop of
// separate velocity() passes, for every rule and for heads of 0, 1 and 3 hidden layers (with
// none, the first Linear is the whole head).
TEST(FlowPolicy, SamplerEqualsEulerStepsOfSeparatePassesForEveryRuleAndDepth) {
  torch::set_num_threads(1);
  GuidanceRule none, pos, facd;
  pos.kind = GuidanceKind::kPositive;
  pos.eta = 2.5;
  facd.kind = GuidanceKind::kFacd;
  facd.eta_plus = 1.5;
  facd.eta_minus = 0.8;
  for (const std::vector<int64_t>& hidden : {std::vector<int64_t>{}, {64}, {64, 32, 48}}) {
    torch::manual_seed(3);
    PolicyConfig config;
    config.chunk_len = 4;
    config.execute_steps = 4;
    config.action_dim = 3;
    config.hidden = hidden;
    FlowPolicy policy(config, state_layout());
    const int64_t n = 5;
    torch::NoGradGuard no_grad;
    torch::Tensor f = encoded_states(policy, n);
    torch::Tensor noise = torch::randn({n, config.chunk_len, config.action_dim});
    for (const GuidanceRule& rule : {none, pos, facd}) {
      const int steps = 7;
      torch::Tensor x = noise.clone();
      for (int k = 0; k < steps; ++k) {
        torch::Tensor t = torch::full({n}, static_cast<float>(k * (1.0 / steps)));
        auto v = [&](int64_t g) { return policy->velocity(f, x, t, torch::full({n}, g, torch::kInt64)); };
        torch::Tensor vu = v(kBranchNone), step = vu;
        if (rule.kind == GuidanceKind::kPositive) step = vu + rule.eta * (v(kBranchPositive) - vu);
        if (rule.kind == GuidanceKind::kFacd) {
          step = vu + rule.eta_plus * (v(kBranchPositive) - vu) - rule.eta_minus * (v(kBranchNegative) - vu);
        }
        x = x + (1.0 / steps) * step;
      }
      torch::Tensor sampled = policy->sample_from_noise(f, noise, rule, steps);
      ASSERT_EQ(sampled.sizes(), noise.sizes());
      EXPECT_TRUE(torch::allclose(sampled, x, 1e-4, 1e-5))
          << "hidden layers " << hidden.size() << ", rule " << static_cast<int>(rule.kind) << ": max difference "
          << (sampled - x).abs().max().item<double>();
      EXPECT_GT((sampled - noise).abs().max().item<double>(), 1e-3);
    }
  }
}

TEST(FlowPolicy, ActionStatisticsStandardiseAndRestore) {
  PolicyConfig config = small_config(PolicyObjective::kSft);
  config.action_dim = 2;
  FlowPolicy policy(config, constant_layout());
  torch::Tensor actions = torch::stack({torch::tensor({1.0f, 3.0f, 5.0f}), torch::tensor({2.0f, 2.0f, 2.0f})}, 1);
  policy->fit_action_normalization(actions);
  EXPECT_NEAR(policy->action_mean()[0].item<double>(), 3.0, 1e-6);
  EXPECT_NEAR(policy->action_std()[0].item<double>(), std::sqrt(8.0 / 3.0), 1e-5);
  EXPECT_NEAR(policy->action_std()[1].item<double>(), 1e-3, 1e-9);  // constant dimension: the floor, not 1
  EXPECT_TRUE(torch::allclose(policy->denormalize_actions(policy->normalize_actions(actions)), actions, 1e-5, 1e-5));
}

TEST(FlowPolicy, FrozenEncoderGetsNoGradient) {
  torch::manual_seed(2);
  PolicyConfig config = small_config(PolicyObjective::kSft);
  config.freeze_encoder = true;
  FlowPolicy policy(config, constant_layout());
  const size_t all = policy->parameters().size();
  EXPECT_EQ(policy->trainable_parameters().size(), all - policy->encoder()->parameters().size());
  at::Generator gen = at::detail::createCPUGenerator(1);
  PolicyBatch b = mixture_batch(policy, 32, 0.5, 0, 0, gen);
  b.obs.obs["state"] = torch::randn({32, 1});
  objective_loss(policy, PolicyObjective::kSft, b, config, gen).loss.backward();
  for (auto& p : policy->encoder()->parameters()) EXPECT_FALSE(p.grad().defined());
}

TEST(PolicyObjectives, RecapIndicatorMakesEverythingNotPositiveNegative) {
  torch::Tensor condition = torch::tensor(std::vector<int64_t>{0, 1, 2, 0, 2});
  torch::Tensor demo = torch::tensor(std::vector<int64_t>{0, 0, 0, 1, 1}).to(torch::kBool);
  torch::Tensor got = recap_indicator(condition, demo);
  EXPECT_TRUE(torch::equal(got, torch::tensor(std::vector<int64_t>{2, 1, 2, 1, 1})));
}

TEST(PolicyObjectives, TermsPerObjective) {
  torch::manual_seed(3);
  PolicyConfig config = small_config(PolicyObjective::kSft);
  FlowPolicy policy(config, constant_layout());
  at::Generator gen = at::detail::createCPUGenerator(5);
  PolicyBatch b = mixture_batch(policy, 200, 0.5, kBranchPositive, kBranchNegative, gen);
  const int64_t positives = (b.condition == kBranchPositive).sum().item<int64_t>();
  EXPECT_EQ(objective_loss(policy, PolicyObjective::kSft, b, config, gen).conditional_terms, 0);
  // PR-CFG: one positive term per positive sample; negatives are not used.
  EXPECT_EQ(objective_loss(policy, PolicyObjective::kPrcfg, b, config, gen).conditional_terms, positives);
  // FACD: about 70% of the 200 labelled samples keep their condition.
  const int64_t facd = objective_loss(policy, PolicyObjective::kFacd, b, config, gen).conditional_terms;
  EXPECT_GT(facd, 110);
  EXPECT_LT(facd, 170);
  config.drop_prob = 0.0;
  EXPECT_EQ(objective_loss(policy, PolicyObjective::kFacd, b, config, gen).conditional_terms, 200);
  EXPECT_EQ(objective_loss(policy, PolicyObjective::kRecap, b, config, gen).conditional_terms, 200);
}

// Data-parallel ranks each evaluate their rows of one global batch (BatchShard): the shares
// of the loss and of its gradient must add up to the one-process loss and gradient, for every
// objective, for uneven splits, and with ranks that hold no row at all.
TEST(PolicyObjectives, ShardsAddUpToTheWholeBatch) {
  const int64_t n = 10;
  auto rows_of = [](const PolicyBatch& b, int64_t begin, int64_t end) {
    PolicyBatch part;
    for (const auto& [key, t] : b.obs.obs) part.obs.obs[key] = t.slice(0, begin, end);
    part.actions = b.actions.slice(0, begin, end);
    part.mask = b.mask.slice(0, begin, end);
    part.condition = b.condition.slice(0, begin, end);
    part.task = b.task.slice(0, begin, end);
    part.demo = b.demo.slice(0, begin, end);
    part.success = b.success.slice(0, begin, end);
    return part;
  };
  for (const int64_t own : {0, 3})  // the last 3 rows the unconditional term's own batch
  for (const UnconditionalSet set : {UnconditionalSet::kAll, UnconditionalSet::kSuccesses})
  for (PolicyObjective objective :
       {PolicyObjective::kSft, PolicyObjective::kPrcfg, PolicyObjective::kFacd, PolicyObjective::kRecap}) {
    if (own > 0 && (objective == PolicyObjective::kSft || objective == PolicyObjective::kRecap)) continue;
    torch::manual_seed(4);
    PolicyConfig config = small_config(objective);
    config.unconditional_set = set;
    FlowPolicy policy(config, constant_layout());
    PolicyBatch b;
    b.obs.obs["state"] = torch::randn({n, 1});
    b.actions = torch::randn({n, 1, 1});
    b.mask = torch::ones({n, 1});
    b.condition = torch::randint(0, 3, {n}, torch::kInt64);
    b.task = torch::randint(0, 2, {n}, torch::kInt64);
    b.demo = torch::randint(0, 2, {n}, torch::kInt64).to(torch::kBool);
    b.success = b.demo.logical_or(torch::randint(0, 2, {n}, torch::kInt64).to(torch::kBool));
    b.unconditional_only = own;
    at::Generator whole_gen = at::detail::createCPUGenerator(11);
    policy->zero_grad();
    const torch::Tensor whole = objective_loss(policy, objective, b, config, whole_gen).loss;
    whole.backward();
    std::vector<torch::Tensor> whole_grads;
    for (auto& p : policy->parameters()) whole_grads.push_back(p.grad().clone());
    for (int world : {1, 3, 12}) {  // 12 > n: two ranks hold nothing
      policy->zero_grad();
      double total = 0.0;
      for (int rank = 0; rank < world; ++rank) {
        const int64_t begin = n * rank / world, end = n * (rank + 1) / world;
        BatchShard shard{b.condition, b.task, b.demo, b.success, begin, end, own};
        at::Generator gen = at::detail::createCPUGenerator(11);  // every rank draws the same
        ObjectiveLoss part = objective_loss(policy, objective, rows_of(b, begin, end), config, gen, &shard);
        part.loss.backward();
        total += part.loss.item<double>();
      }
      EXPECT_NEAR(total, whole.item<double>(), 1e-5) << objective_name(objective) << " over " << world;
      size_t i = 0;
      for (auto& p : policy->parameters()) {
        ASSERT_TRUE(p.grad().defined());
        EXPECT_LT((p.grad() - whole_grads[i++]).abs().max().item<double>(), 1e-5)
            << objective_name(objective) << " over " << world;
      }
    }
  }
}

// A batch of random one-step chunks with the given conditions, dense tasks and outcomes (no
// demonstrations), drawn from LibTorch's global generator.
PolicyBatch labelled_batch(const std::vector<int64_t>& condition, const std::vector<int64_t>& task,
                           const std::vector<int64_t>& success) {
  const int64_t n = static_cast<int64_t>(condition.size());
  PolicyBatch b;
  b.obs.obs["state"] = torch::randn({n, 1});
  b.actions = torch::randn({n, 1, 1});
  b.mask = torch::ones({n, 1});
  b.condition = torch::tensor(condition);
  b.task = torch::tensor(task);
  b.demo = torch::zeros({n}, torch::kBool);
  b.success = torch::tensor(success).to(torch::kBool);
  return b;
}

// The rows `index` of a batch of the "state" layout, as a batch of their own.
PolicyBatch rows_at(const PolicyBatch& b, const torch::Tensor& index) {
  PolicyBatch out;
  out.obs.obs["state"] = b.obs.obs.at("state").index_select(0, index);
  out.actions = b.actions.index_select(0, index);
  out.mask = b.mask.index_select(0, index);
  out.condition = b.condition.index_select(0, index);
  out.task = b.task.index_select(0, index);
  out.demo = b.demo.index_select(0, index);
  out.success = b.success.index_select(0, index);
  return out;
}

// unconditional_set = successes: the g = none term of eq (14) and (16) covers the rows of
// successful episodes only, as a mean over them. Checked against an independent computation:
// PR-CFG on a batch whose failed rows hold no positive equals PR-CFG with every row
// unconditional on the batch of its successful rows alone (the same rows, the same draws).
TEST(PolicyObjectives, SuccessesOnlyUnconditionalTermIsTheMeanOverSuccessfulRows) {
  torch::manual_seed(5);
  PolicyConfig config = small_config(PolicyObjective::kPrcfg);
  FlowPolicy policy(config, constant_layout());
  // Positives only among the successes; failures hold none and negatives.
  const PolicyBatch b = labelled_batch({1, 2, 0, 1, 0, 2, 1, 2, 0, 0, 2, 1}, {0, 0, 1, 1, 0, 1, 0, 1, 1, 0, 0, 1},
                                       {1, 0, 1, 1, 0, 0, 1, 0, 1, 1, 0, 1});
  torch::Tensor keep = b.success.nonzero().reshape({-1});
  const PolicyBatch successes = rows_at(b, keep);

  PolicyConfig only = config;
  only.unconditional_set = UnconditionalSet::kSuccesses;
  at::Generator g1 = at::detail::createCPUGenerator(3), g2 = at::detail::createCPUGenerator(3);
  const ObjectiveLoss restricted = objective_loss(policy, PolicyObjective::kPrcfg, b, only, g1);
  const ObjectiveLoss reference = objective_loss(policy, PolicyObjective::kPrcfg, successes, config, g2);
  EXPECT_EQ(restricted.unconditional_terms, keep.numel());
  EXPECT_EQ(restricted.conditional_terms, 4);
  EXPECT_NEAR(restricted.loss.item<double>(), reference.loss.item<double>(), 1e-6);
  EXPECT_NEAR(restricted.unconditional, reference.unconditional, 1e-6);

  // FACD: the conditional terms still see every labelled row, failures' negatives included.
  PolicyConfig facd = only;
  facd.drop_prob = 0.0;
  at::Generator g3 = at::detail::createCPUGenerator(3);
  const ObjectiveLoss f = objective_loss(policy, PolicyObjective::kFacd, b, facd, g3);
  EXPECT_EQ(f.unconditional_terms, keep.numel());
  EXPECT_EQ(f.conditional_terms, (b.condition != 0).sum().item<int64_t>());

  // Without outcomes the set cannot be taken: an error, not a silent fallback to every row.
  PolicyBatch unlabelled = b;
  unlabelled.success = torch::Tensor();
  at::Generator g4 = at::detail::createCPUGenerator(3);
  EXPECT_THROW(objective_loss(policy, PolicyObjective::kPrcfg, unlabelled, only, g4), Error);
}

// unconditional_batch: the last rows of a batch are the unconditional term's own. Checked
// against an independent computation: PR-CFG on [shared rows without a positive | own rows]
// equals SFT on the own rows alone (the same rows, the same draws), so no shared row reaches
// the unconditional term; FACD's conditional terms read the shared rows alone, its
// unconditional term only the own rows' successes under "successes".
TEST(PolicyObjectives, AnOwnUnconditionalBatchTrainsTheUnconditionalTermAlone) {
  const int64_t n = 12, own = 5;
  torch::manual_seed(6);
  PolicyConfig config = small_config(PolicyObjective::kPrcfg);
  FlowPolicy policy(config, constant_layout());
  // Shared rows 0..6: none and negatives only; own rows 7..11: positives that must be ignored.
  PolicyBatch b = labelled_batch({0, 2, 2, 0, 2, 0, 2, 1, 1, 0, 1, 2}, {0, 0, 1, 1, 0, 1, 0, 1, 1, 0, 0, 1},
                                 {1, 0, 0, 1, 0, 1, 0, 1, 1, 0, 1, 1});
  b.unconditional_only = own;
  const PolicyBatch mine = rows_at(b, torch::arange(n - own, n, torch::kInt64));

  at::Generator g1 = at::detail::createCPUGenerator(3), g2 = at::detail::createCPUGenerator(3);
  const ObjectiveLoss split = objective_loss(policy, PolicyObjective::kPrcfg, b, config, g1);
  const ObjectiveLoss reference = objective_loss(policy, PolicyObjective::kSft, mine, config, g2);
  EXPECT_EQ(split.unconditional_terms, own);
  EXPECT_EQ(split.conditional_terms, 0);  // the own rows' positives train nothing
  EXPECT_NEAR(split.loss.item<double>(), reference.loss.item<double>(), 1e-6);

  PolicyConfig facd = config;
  facd.drop_prob = 0.0;
  at::Generator g3 = at::detail::createCPUGenerator(3);
  const ObjectiveLoss f = objective_loss(policy, PolicyObjective::kFacd, b, facd, g3);
  EXPECT_EQ(f.unconditional_terms, own);
  EXPECT_EQ(f.conditional_terms, 4);  // the shared rows' negatives
  facd.unconditional_set = UnconditionalSet::kSuccesses;
  at::Generator g4 = at::detail::createCPUGenerator(3);
  EXPECT_EQ(objective_loss(policy, PolicyObjective::kFacd, b, facd, g4).unconditional_terms, 4);

  // SFT and ReCAP have no unconditional term to give rows to; a batch of own rows alone has
  // no shared rows for the conditional terms: errors, not a silent reading.
  at::Generator g5 = at::detail::createCPUGenerator(3);
  EXPECT_THROW(objective_loss(policy, PolicyObjective::kSft, b, config, g5), Error);
  PolicyBatch all_own = b;
  all_own.unconditional_only = n;
  EXPECT_THROW(objective_loss(policy, PolicyObjective::kPrcfg, all_own, config, g5), Error);
}

// In-process shards (threads > 1, issue 14): the master's gradient after
// sharded_objective_gradient is the whole batch's gradient, the loss the whole batch's loss,
// and the generator ends where one unsharded step leaves it; for every objective, an uneven
// split, and more shards than some objectives' conditional terms.
TEST(PolicyObjectives, InProcessShardsGiveTheWholeBatchGradient) {
  std::vector<Episode> episodes;
  std::map<std::string, std::vector<int16_t>> conditions;
  for (int64_t i = 0; i < 3; ++i) {
    Episode e;
    e.info.name = "demo_" + std::to_string(i);
    e.info.num_samples = 9 + i;
    e.info.task_id = i % 2;
    e.info.source = i == 0 ? EpisodeSource::kDemo : EpisodeSource::kRollout;
    e.actions = NdArray<float>({e.length(), kActionDim});
    e.float_obs["state"] = NdArray<float>({e.length(), 1});
    std::vector<int16_t> c;
    for (int64_t t = 0; t < e.length(); ++t) {
      for (int64_t j = 0; j < kActionDim; ++j) e.actions.at(t, j) = static_cast<float>(std::sin(0.3 * t + j + i));
      e.float_obs["state"].at(t, 0) = static_cast<float>(0.1 * t - i);
      c.push_back(static_cast<int16_t>((t + i) % 3));
    }
    conditions[e.info.name] = c;
    episodes.push_back(e);
  }
  std::vector<const Episode*> pointers;
  for (const auto& e : episodes) pointers.push_back(&e);
  const int64_t chunk_len = 3;
  PolicyChunks chunks(pointers, constant_layout(), chunk_len, 1024, 16, conditions);
  const torch::Tensor frames = torch::tensor(std::vector<int64_t>{0, 4, 8, 9, 12, 15, 17, 20, 22, 29, 1});
  for (PolicyObjective objective :
       {PolicyObjective::kSft, PolicyObjective::kPrcfg, PolicyObjective::kFacd, PolicyObjective::kRecap}) {
    PolicyConfig config = small_config(objective);
    config.action_dim = kActionDim;
    config.chunk_len = chunk_len;
    config.hidden = {32};
    torch::manual_seed(5);
    FlowPolicy policy(config, constant_layout());
    policy->fit_action_normalization(chunks.actions());
    policy->encoder()->fit_normalization(chunks.vector_obs());
    at::Generator whole_gen = at::detail::createCPUGenerator(11);
    policy->zero_grad();
    PolicyBatch whole_batch = chunks.batch(frames);
    whole_batch.actions = policy->normalize_actions(whole_batch.actions);
    const ObjectiveLoss whole = objective_loss(policy, objective, whole_batch, config, whole_gen);
    whole.loss.backward();
    std::vector<torch::Tensor> whole_grads;
    for (auto& p : policy->parameters()) whole_grads.push_back(p.grad().clone());
    const double next_draw = torch::rand({1}, whole_gen).item<double>();
    for (int shards : {2, 3}) {
      nn::ShardThreads threads(shards);
      nn::ShardReplicas<FlowPolicy> replicas(policy, shards, [&] { return FlowPolicy(config, constant_layout()); });
      std::vector<std::vector<torch::Tensor>> runs;
      for (int run = 0; run < 2; ++run) {
        policy->zero_grad();
        at::Generator gen = at::detail::createCPUGenerator(11);
        const ObjectiveLoss sharded =
            sharded_objective_gradient(threads, replicas, chunks, frames, 0, objective, config, gen);
        const std::string what = objective_name(objective) + " in " + std::to_string(shards) + " shards";
        EXPECT_NEAR(sharded.loss.item<double>(), whole.loss.item<double>(), 1e-5) << what;
        EXPECT_EQ(sharded.conditional_terms, whole.conditional_terms) << what;
        EXPECT_EQ(sharded.unconditional_terms, whole.unconditional_terms) << what;
        EXPECT_EQ(torch::rand({1}, gen).item<double>(), next_draw) << what;
        std::vector<torch::Tensor> grads;
        size_t i = 0;
        for (auto& p : policy->parameters()) {
          ASSERT_TRUE(p.grad().defined()) << what;
          const double scale = std::max(1e-3, whole_grads[i].abs().max().item<double>());
          EXPECT_LT((p.grad() - whole_grads[i]).abs().max().item<double>(), 1e-5 * scale) << what << ", tensor " << i;
          grads.push_back(p.grad().clone());
          ++i;
        }
        runs.push_back(grads);
      }
      // The same shards give the same bits.
      for (size_t i = 0; i < runs[0].size(); ++i) EXPECT_TRUE(torch::equal(runs[0][i], runs[1][i]));
    }
  }
}

TEST(PolicyChunks, PadsWithTheLastActionAndMasksThePadding) {
  Episode e;
  e.info.name = "demo_0";
  e.info.num_samples = 4;
  e.info.task_id = 5;
  e.info.source = EpisodeSource::kRollout;
  e.actions = NdArray<float>({4, kActionDim});
  e.float_obs["state"] = NdArray<float>({4, 1});
  for (int64_t t = 0; t < 4; ++t) {
    for (int64_t j = 0; j < kActionDim; ++j) e.actions.at(t, j) = static_cast<float>(10 * t + j);
    e.float_obs["state"].at(t, 0) = static_cast<float>(t);
  }
  Episode d = e;
  d.info.name = "demo_1";
  d.info.source = EpisodeSource::kDemo;
  d.info.task_id = 9;
  std::map<std::string, std::vector<int16_t>> cond = {{"demo_0", {0, 1, 2, 1}}, {"demo_1", {2, 2, 2, 2}}};
  PolicyChunks chunks({&e, &d}, constant_layout(), 3, 1024, 16, cond);
  EXPECT_EQ(chunks.num_frames(), 8);
  EXPECT_EQ(chunks.num_tasks(), 2);
  EXPECT_EQ(chunks.count_condition(kBranchNegative), 5);
  PolicyBatch b = chunks.batch(torch::tensor(std::vector<int64_t>{2, 3, 4}));
  // Frame 2 of demo_0: actions of frames 2, 3, 3 (repeat), mask 1, 1, 0.
  EXPECT_FLOAT_EQ(b.actions[0][0][0].item<float>(), 20.0f);
  EXPECT_FLOAT_EQ(b.actions[0][1][6].item<float>(), 36.0f);
  EXPECT_FLOAT_EQ(b.actions[0][2][6].item<float>(), 36.0f);
  EXPECT_TRUE(torch::equal(b.mask[0], torch::tensor({1.0f, 1.0f, 0.0f})));
  EXPECT_TRUE(torch::equal(b.mask[1], torch::tensor({1.0f, 0.0f, 0.0f})));
  // Frame 4 is demo_1's first frame: a full chunk of its own actions, never demo_0's.
  EXPECT_TRUE(torch::equal(b.mask[2], torch::tensor({1.0f, 1.0f, 1.0f})));
  EXPECT_FLOAT_EQ(b.actions[2][2][0].item<float>(), 20.0f);
  EXPECT_FLOAT_EQ(b.obs.obs.at("state")[1][0].item<float>(), 3.0f);
  EXPECT_TRUE(torch::equal(b.condition, torch::tensor(std::vector<int64_t>{2, 1, 2})));
  EXPECT_TRUE(torch::equal(b.task, torch::tensor(std::vector<int64_t>{0, 0, 1})));
  EXPECT_TRUE(torch::equal(b.demo.to(torch::kInt64), torch::tensor(std::vector<int64_t>{0, 0, 1})));
  // A failed rollout's frames are not successes; a demonstration's always are.
  EXPECT_TRUE(torch::equal(b.success.to(torch::kInt64), torch::tensor(std::vector<int64_t>{0, 0, 1})));
  Episode won = e;
  won.info.success = true;
  PolicyChunks with_success({&won, &d}, constant_layout(), 3, 1024, 16, cond);
  EXPECT_TRUE(torch::equal(with_success.batch(torch::tensor(std::vector<int64_t>{2, 3, 4})).success.to(torch::kInt64),
                           torch::tensor(std::vector<int64_t>{1, 1, 1})));
  // A frame outside the chunks is an error, not a read past the tables.
  EXPECT_THROW(chunks.batch(torch::tensor(std::vector<int64_t>{2, 8})), Error);
  EXPECT_THROW(chunks.shard(torch::tensor(std::vector<int64_t>{-1}), 0, 1), Error);
  std::map<std::string, std::vector<int16_t>> bad = {{"demo_0", {0, 1, 7, 1}}, {"demo_1", {0, 0, 0, 0}}};
  EXPECT_THROW(PolicyChunks({&e, &d}, constant_layout(), 3, 1024, 16, bad), Error);
}

// Episodes of `n` frames each, a demonstration or a rollout, for the sampler.
Episode sampler_episode(const std::string& name, int64_t n, EpisodeSource source) {
  Episode e;
  e.info.name = name;
  e.info.num_samples = n;
  e.info.task_id = 0;
  e.info.source = source;
  e.actions = NdArray<float>({n, kActionDim});
  e.float_obs["state"] = NdArray<float>({n, 1});
  return e;
}

TEST(ChunkStartSampler, UniformEpochsByDefaultAndAFixedDemoShareOnRequest) {
  // 10 demonstration frames (global 0..9) and 90 rollout frames (10..99).
  const Episode demo = sampler_episode("demo_0", 10, EpisodeSource::kDemo);
  const Episode rollout = sampler_episode("demo_1", 90, EpisodeSource::kRollout);
  PolicyChunks chunks({&demo, &rollout}, constant_layout(), 3, 1024, 16, {});
  auto count_demo = [](const torch::Tensor& starts) { return (starts < 10).sum().item<int64_t>(); };

  // demo_fraction 0: one group; 5 batches of 20 are one epoch, every frame exactly once.
  ChunkStartSampler uniform(chunks, 20, 0.0, 7);
  EXPECT_EQ(uniform.per_batch(), (std::vector<int64_t>{20}));
  std::vector<int64_t> seen(100, 0);
  for (int b = 0; b < 5; ++b) {
    torch::Tensor s = uniform.next();
    ASSERT_EQ(s.numel(), 20);
    for (int64_t i = 0; i < s.numel(); ++i) ++seen[static_cast<size_t>(s[i].item<int64_t>())];
  }
  for (int64_t c : seen) EXPECT_EQ(c, 1);

  // demo_fraction 0.5: half of every batch from the 10 demonstration frames, whatever the mix.
  ChunkStartSampler mixed(chunks, 20, 0.5, 7);
  EXPECT_EQ(mixed.per_batch(), (std::vector<int64_t>{10, 10}));
  for (int b = 0; b < 6; ++b) EXPECT_EQ(count_demo(mixed.next()), 10) << "batch " << b;
  // A share larger than the demonstrations gives all of them; at least one start of each kind.
  EXPECT_EQ(ChunkStartSampler(chunks, 40, 0.9, 7).per_batch(), (std::vector<int64_t>{10, 4}));
  EXPECT_EQ(ChunkStartSampler(chunks, 20, 0.001, 7).per_batch(), (std::vector<int64_t>{1, 19}));
  // A set of demonstrations only (round 0) samples uniformly whatever the share.
  PolicyChunks demos_only({&demo}, constant_layout(), 3, 1024, 16, {});
  EXPECT_EQ(ChunkStartSampler(demos_only, 8, 0.5, 7).per_batch(), (std::vector<int64_t>{8}));
  // The same seed draws the same batches.
  ChunkStartSampler again(chunks, 20, 0.5, 7), other(chunks, 20, 0.5, 8);
  {
    // An own unconditional batch: 6 more starts per batch, all of them from successful
    // episodes under `successes_only` (here the demonstrations, 0..9; the rollout failed).
    ChunkStartSampler own(chunks, 20, 0.0, 7, 6, true);
    EXPECT_EQ(own.per_batch(), (std::vector<int64_t>{20, 6}));
    EXPECT_EQ(own.unconditional_only(), 6);
    for (int b = 0; b < 4; ++b) {
      torch::Tensor s = own.next();
      ASSERT_EQ(s.numel(), 26);
      EXPECT_EQ(count_demo(s.slice(0, 20)), 6) << "batch " << b;
    }
    // Over every frame: the group holds all 100; none without a successful frame.
    EXPECT_EQ(ChunkStartSampler(chunks, 20, 0.0, 7, 6, false).per_batch(), (std::vector<int64_t>{20, 6}));
    PolicyChunks failures({&rollout}, constant_layout(), 3, 1024, 16, {});
    EXPECT_EQ(ChunkStartSampler(failures, 20, 0.0, 7, 6, true).unconditional_only(), 0);
    // Without one, the batches are those of the plain sampler.
    ChunkStartSampler plain(chunks, 20, 0.0, 7), zero(chunks, 20, 0.0, 7, 0, true);
    EXPECT_TRUE(torch::equal(plain.next(), zero.next()));
  }
  ChunkStartSampler first(chunks, 20, 0.5, 7);
  const torch::Tensor a = first.next();
  EXPECT_TRUE(torch::equal(a, again.next()));
  EXPECT_FALSE(torch::equal(a, other.next()));
}

}  // namespace
}  // namespace pace

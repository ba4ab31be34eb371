// The fused path (PolicyConfig::fused_kernels: nn::fused_mlp for the velocity MLP and the
// encoder's state MLPs, the fused flow-matching loss, the fused Euler sampler, and the
// graph-free training gradient of policy/graph_free_objective.h) against LibTorch's autograd
// path, the reference, on the same weights, batches and draws: every objective's loss, term
// statistics, gradients and the weights after one AdamW step with condition dropout, on one
// process and as data-parallel shares, through the fused operators' graph and without a graph;
// and the sampler for every guidance rule and depth.
//
// Tolerances (stated once, used below). Loss and term means: relative 1e-5. Gradients:
// |fused - reference| <= 1e-5 + 1e-3 |reference| element-wise, and the whole gradient's
// relative 2-norm error below 1e-4 (float sums of a few hundred terms in another order; an
// objective weighted differently or a mask ignored is off by far more). Weights after one step:
// 1e-5 absolute (AdamW's first step moves each weight by about lr sign(g), so a flipped or
// missing gradient moves it by 2e-3). Sampler: allclose rtol 1e-4, atol 1e-5, as the reference
// sampler is checked against separate passes in test_flow_policy.cpp.
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/error.h"
#include "nn/fused_adamw.h"
#include "policy/flow_policy.h"
#include "policy/graph_free_objective.h"
#include "policy/objectives.h"

namespace pace {
namespace {

nn::ObservationLayout two_key_layout() {
  nn::ObservationLayout layout;
  // Two MLP branches and the `features` key's Linear projection, and the instruction.
  layout.keys = {{"features", {6}, false}, {"proprio", {4}, false}, {"state", {9}, false}};
  layout.instruction = true;
  return layout;
}

PolicyConfig config_for(PolicyObjective objective, bool fused) {
  PolicyConfig c;
  c.objective = objective;
  c.chunk_len = 5;
  c.execute_steps = 3;
  c.action_dim = 3;
  c.obs_dim = 24;
  c.encoder.vector_hidden = 20;
  c.encoder.key_embed = 16;
  c.encoder.instruction_vocab = 32;
  c.encoder.max_words = 4;
  c.hidden = {48, 40};
  c.drop_prob = 0.3;  // condition dropout in facd and recap
  c.fused_kernels = fused;
  return c;
}

// A policy of `config` whose weights are those of `seed`, whatever the path.
FlowPolicy policy_of(const PolicyConfig& config, uint64_t seed) {
  torch::manual_seed(seed);
  FlowPolicy policy(config, two_key_layout());
  torch::NoGradGuard no_grad;
  for (auto& p : policy->parameters()) p.normal_(0.0, 0.2);  // away from the init: every branch's weights differ
  return policy;
}

PolicyBatch random_batch(int64_t n, const PolicyConfig& config, uint64_t seed) {
  torch::manual_seed(seed);
  PolicyBatch b;
  b.obs.obs["features"] = torch::randn({n, 6});
  b.obs.obs["proprio"] = torch::randn({n, 4});
  b.obs.obs["state"] = torch::randn({n, 9});
  b.obs.instruction_words =
      torch::randint(0, config.encoder.instruction_vocab + 1, {n, config.encoder.max_words}, torch::kInt64);
  b.actions = torch::randn({n, config.chunk_len, config.action_dim});
  // Chunks that run past their episode's end: the last steps are padding.
  b.mask = (torch::arange(config.chunk_len).unsqueeze(0) < torch::randint(1, config.chunk_len + 1, {n, 1}))
               .to(torch::kFloat32);
  b.condition = torch::randint(0, 3, {n}, torch::kInt64);
  b.task = torch::randint(0, 3, {n}, torch::kInt64);
  b.demo = torch::randint(0, 2, {n}, torch::kInt64).to(torch::kBool);
  b.success = b.demo.logical_or(torch::randint(0, 2, {n}, torch::kInt64).to(torch::kBool));
  return b;
}

void expect_close_gradients(const std::vector<torch::Tensor>& fused, const std::vector<torch::Tensor>& reference,
                            const std::string& what) {
  ASSERT_EQ(fused.size(), reference.size()) << what;
  double diff2 = 0.0, ref2 = 0.0;
  for (size_t i = 0; i < fused.size(); ++i) {
    ASSERT_TRUE(fused[i].defined()) << what << ": parameter " << i;
    const torch::Tensor d = (fused[i] - reference[i]).abs();
    EXPECT_LE((d - 1e-3 * reference[i].abs()).max().item<double>(), 1e-5)
        << what << ": parameter " << i << " differs by " << d.max().item<double>();
    diff2 += d.pow(2).sum().item<double>();
    ref2 += reference[i].pow(2).sum().item<double>();
  }
  EXPECT_GT(ref2, 0.0) << what;
  EXPECT_LT(std::sqrt(diff2 / ref2), 1e-4) << what;
}

std::vector<torch::Tensor> gradients(FlowPolicy& policy) {
  std::vector<torch::Tensor> out;
  for (auto& p : policy->trainable_parameters()) out.push_back(p.grad().defined() ? p.grad().clone() : torch::Tensor());
  return out;
}

// The fused path's terms (plain loops) against LibTorch's operators: the same rows, conditions
// and weights bit for bit, and the generator left in the same state, for every objective, both
// unconditional sets, with and without the unconditional term's own rows, over batches where
// some tasks have no positives and draws at the dropout's edge.
TEST(FusedPolicy, NativeTermsEqualTheReferenceBitForBit) {
  for (const UnconditionalSet set : {UnconditionalSet::kAll, UnconditionalSet::kSuccesses}) {
    for (PolicyObjective objective :
         {PolicyObjective::kSft, PolicyObjective::kPrcfg, PolicyObjective::kFacd, PolicyObjective::kRecap}) {
      const bool own_rows_allowed = objective == PolicyObjective::kPrcfg || objective == PolicyObjective::kFacd;
      for (const int64_t own : {int64_t{0}, int64_t{7}}) {
        if (own > 0 && !own_rows_allowed) continue;
        for (uint64_t seed = 1; seed <= 20; ++seed) {
          const std::string what = objective_name(objective) + ", " + unconditional_set_name(set) + ", own " +
                                   std::to_string(own) + ", seed " + std::to_string(seed);
          PolicyConfig config = config_for(objective, true);
          config.unconditional_set = set;
          config.beta_pos = 0.7 + 0.1 * static_cast<double>(seed);
          config.drop_prob = seed % 5 == 0 ? 0.0 : 0.3;
          const int64_t n = 5 + static_cast<int64_t>(seed) * 3;
          const PolicyBatch batch = random_batch(n, config, seed);
          const BatchLabels labels{batch.condition, (batch.task * static_cast<int64_t>(seed % 3 + 1)) % 4, batch.demo,
                                   batch.success};
          at::Generator ref_gen = at::detail::createCPUGenerator(seed),
                        native_gen = at::detail::createCPUGenerator(seed);
          const ObjectiveTerms ref = objective_terms(objective, labels, n - own, config, ref_gen, false);
          const ObjectiveTerms native = objective_terms(objective, labels, n - own, config, native_gen, true);
          ASSERT_EQ(native.rows.scalar_type(), torch::kInt64) << what;
          ASSERT_EQ(native.cond.scalar_type(), torch::kInt64) << what;
          ASSERT_EQ(native.weight.scalar_type(), torch::kFloat32) << what;
          EXPECT_TRUE(torch::equal(native.rows, ref.rows)) << what;
          EXPECT_TRUE(torch::equal(native.cond, ref.cond.to(torch::kInt64))) << what;
          EXPECT_TRUE(torch::equal(native.weight, ref.weight.to(torch::kFloat32))) << what;
          // The next draw is the same: both consumed the same numbers.
          EXPECT_TRUE(torch::equal(torch::rand({4}, ref_gen), torch::rand({4}, native_gen))) << what;
        }
      }
    }
  }
}

// The fused path's two ways to the gradient: its operators' autograd graph (objective_loss and
// backward) and the graph-free step (objective_gradient), both against the reference.
TEST(FusedPolicy, EveryObjectiveGivesTheReferenceLossGradientsAndStep) {
  torch::set_num_threads(1);
  const int64_t n = 37;
  for (const bool graph_free : {false, true}) {
    for (const UnconditionalSet set : {UnconditionalSet::kAll, UnconditionalSet::kSuccesses}) {
      for (PolicyObjective objective :
           {PolicyObjective::kSft, PolicyObjective::kPrcfg, PolicyObjective::kFacd, PolicyObjective::kRecap}) {
        const std::string what = objective_name(objective) + ", unconditional set " + unconditional_set_name(set) +
                                 (graph_free ? ", graph-free" : ", fused operators");
        PolicyConfig ref_config = config_for(objective, false), fused_config = config_for(objective, true);
        ref_config.unconditional_set = fused_config.unconditional_set = set;
        FlowPolicy reference = policy_of(ref_config, 5), fused = policy_of(fused_config, 5);
        ASSERT_TRUE(graph_free_supported(fused));
        ASSERT_FALSE(graph_free_supported(reference));
        const PolicyBatch batch = random_batch(n, ref_config, 9);
        at::Generator ref_gen = at::detail::createCPUGenerator(13), fused_gen = at::detail::createCPUGenerator(13);
        nn::FusedAdamW ref_opt(reference->trainable_parameters(), torch::optim::AdamWOptions(1e-3).weight_decay(1e-4));
        nn::FusedAdamW fused_opt(fused->trainable_parameters(), torch::optim::AdamWOptions(1e-3).weight_decay(1e-4));
        ref_opt.zero_grad();
        fused_opt.zero_grad();
        const ObjectiveLoss ref_loss = objective_loss(reference, objective, batch, ref_config, ref_gen);
        ref_loss.loss.backward();
        ObjectiveLoss fused_loss;
        if (graph_free) {
          fused_loss = objective_gradient(fused, objective, batch, fused_config, fused_gen);
        } else {
          fused_loss = objective_loss(fused, objective, batch, fused_config, fused_gen);
          fused_loss.loss.backward();
        }
        EXPECT_NEAR(fused_loss.loss.item<double>(), ref_loss.loss.item<double>(), 1e-5 * ref_loss.loss.item<double>())
            << what;
        EXPECT_EQ(fused_loss.unconditional_terms, ref_loss.unconditional_terms) << what;
        EXPECT_EQ(fused_loss.conditional_terms, ref_loss.conditional_terms) << what;
        EXPECT_NEAR(fused_loss.unconditional_sum, ref_loss.unconditional_sum, 1e-5 * ref_loss.unconditional_sum)
            << what;
        EXPECT_NEAR(fused_loss.conditional_sum, ref_loss.conditional_sum, 1e-5 * std::abs(ref_loss.conditional_sum))
            << what;
        if (objective == PolicyObjective::kFacd || objective == PolicyObjective::kRecap) {
          EXPECT_GT(ref_loss.conditional_terms, 0) << what;  // the dropout kept some conditions
        }
        // Both generators consumed the same draws.
        EXPECT_TRUE(torch::equal(torch::rand({4}, ref_gen), torch::rand({4}, fused_gen))) << what;
        expect_close_gradients(gradients(fused), gradients(reference), what);
        ref_opt.step();
        fused_opt.step();
        const auto ref_params = reference->trainable_parameters(), fused_params = fused->trainable_parameters();
        for (size_t i = 0; i < ref_params.size(); ++i) {
          EXPECT_LE((fused_params[i] - ref_params[i]).abs().max().item<double>(), 1e-5)
              << what << ": parameter " << i << " after one step";
        }
      }
    }
  }
}

// Bad batches end in a pace::Error before anything is written: a key of another width, the
// instruction's words of another row count, chunks of another row count.
TEST(FusedPolicy, GraphFreeGradientRefusesBatchesThatDoNotMatch) {
  torch::set_num_threads(1);
  const PolicyConfig config = config_for(PolicyObjective::kSft, true);
  FlowPolicy policy = policy_of(config, 7);
  const PolicyBatch good = random_batch(9, config, 4);
  PolicyBatch wide = good, words = good, chunks = good;
  wide.obs.obs["state"] = torch::randn({9, 8});
  words.obs.instruction_words = good.obs.instruction_words.slice(0, 0, 5);
  chunks.actions = good.actions.slice(0, 0, 5);
  for (const PolicyBatch* bad : {&wide, &words, &chunks}) {
    at::Generator gen = at::detail::createCPUGenerator(3);
    EXPECT_THROW(objective_gradient(policy, PolicyObjective::kSft, *bad, config, gen), Error);
  }
  at::Generator gen = at::detail::createCPUGenerator(3);
  EXPECT_NO_THROW(objective_gradient(policy, PolicyObjective::kSft, good, config, gen));
}

// The graph-free step over other shapes: a head without hidden layers, with one and with three,
// an encoder MLP of another width, batches of one row and of many.
TEST(FusedPolicy, GraphFreeGradientMatchesTheReferenceOverShapes) {
  torch::set_num_threads(1);
  struct Shape {
    std::vector<int64_t> hidden;
    int64_t vector_hidden, rows;
  };
  for (const Shape& shape : {Shape{{}, 20, 17}, Shape{{32}, 8, 1}, Shape{{48, 40, 24}, 33, 64}}) {
    const std::string what = "head layers " + std::to_string(shape.hidden.size()) + ", encoder width " +
                             std::to_string(shape.vector_hidden) + ", rows " + std::to_string(shape.rows);
    PolicyConfig ref_config = config_for(PolicyObjective::kFacd, false), fused_config = ref_config;
    ref_config.hidden = fused_config.hidden = shape.hidden;
    ref_config.encoder.vector_hidden = fused_config.encoder.vector_hidden = shape.vector_hidden;
    ref_config.drop_prob = fused_config.drop_prob = 0.0;  // every row's condition kept: terms even at one row
    fused_config.fused_kernels = true;
    FlowPolicy reference = policy_of(ref_config, 11), fused = policy_of(fused_config, 11);
    const PolicyBatch batch = random_batch(shape.rows, ref_config, 12);
    at::Generator ref_gen = at::detail::createCPUGenerator(2), fused_gen = at::detail::createCPUGenerator(2);
    reference->zero_grad();
    const ObjectiveLoss ref_loss = objective_loss(reference, PolicyObjective::kFacd, batch, ref_config, ref_gen);
    ref_loss.loss.backward();
    const ObjectiveLoss got = objective_gradient(fused, PolicyObjective::kFacd, batch, fused_config, fused_gen);
    EXPECT_NEAR(got.loss.item<double>(), ref_loss.loss.item<double>(), 1e-5 * ref_loss.loss.item<double>()) << what;
    expect_close_gradients(gradients(fused), gradients(reference), what);
  }
}

// objective_gradient writes every trainable parameter's gradient: the same call twice gives the
// same gradient (not twice it), a spoiled gradient is overwritten, and the same inputs give the
// same bits. With the encoder frozen, its parameters get none and the rest match the reference.
TEST(FusedPolicy, GraphFreeGradientIsWrittenNotAddedAndKeepsAFrozenEncoderOut) {
  torch::set_num_threads(1);
  const int64_t n = 29;
  const PolicyConfig config = config_for(PolicyObjective::kFacd, true);
  FlowPolicy policy = policy_of(config, 7);
  const PolicyBatch batch = random_batch(n, config, 4);
  at::Generator first = at::detail::createCPUGenerator(3);
  objective_gradient(policy, PolicyObjective::kFacd, batch, config, first);
  const std::vector<torch::Tensor> once = gradients(policy);
  for (auto& p : policy->trainable_parameters()) p.mutable_grad().fill_(1e3);
  at::Generator second = at::detail::createCPUGenerator(3);
  objective_gradient(policy, PolicyObjective::kFacd, batch, config, second);
  const std::vector<torch::Tensor> twice = gradients(policy);
  ASSERT_EQ(once.size(), twice.size());
  for (size_t i = 0; i < once.size(); ++i) EXPECT_TRUE(torch::equal(once[i], twice[i])) << "parameter " << i;

  PolicyConfig frozen_config = config;
  frozen_config.freeze_encoder = true;
  PolicyConfig frozen_reference_config = config_for(PolicyObjective::kFacd, false);
  frozen_reference_config.freeze_encoder = true;
  FlowPolicy frozen = policy_of(frozen_config, 7), reference = policy_of(frozen_reference_config, 7);
  ASSERT_LT(frozen->trainable_parameters().size(), frozen->parameters().size());
  at::Generator gen = at::detail::createCPUGenerator(3), ref_gen = at::detail::createCPUGenerator(3);
  objective_gradient(frozen, PolicyObjective::kFacd, batch, frozen_config, gen);
  reference->zero_grad();
  objective_loss(reference, PolicyObjective::kFacd, batch, frozen_reference_config, ref_gen).loss.backward();
  for (const auto& p : frozen->encoder()->parameters()) EXPECT_FALSE(p.grad().defined());
  expect_close_gradients(gradients(frozen), gradients(reference), "frozen encoder");
}

TEST(FusedPolicy, DataParallelSharesGiveTheReferenceGradients) {
  torch::set_num_threads(1);
  const int64_t n = 23;
  for (PolicyObjective objective : {PolicyObjective::kPrcfg, PolicyObjective::kFacd}) {
    const PolicyConfig ref_config = config_for(objective, false), fused_config = config_for(objective, true);
    const PolicyBatch batch = random_batch(n, ref_config, 3);
    // Each share's gradient through the graph, added up, or written by objective_gradient and
    // added up here; shares of 0 .. n / 2 rows and n / 2 .. n, and one with no rows of the batch.
    auto shares = [&](const PolicyConfig& config, bool graph_free) {
      FlowPolicy policy = policy_of(config, 8);
      policy->zero_grad();
      std::vector<torch::Tensor> sum;
      double total = 0.0;
      for (int rank = 0; rank < 3; ++rank) {
        const int64_t begin = rank < 2 ? n * rank / 2 : n, end = rank < 2 ? n * (rank + 1) / 2 : n;
        BatchShard shard{batch.condition, batch.task, batch.demo, batch.success, begin, end};
        PolicyBatch part;
        for (const auto& [key, t] : batch.obs.obs) part.obs.obs[key] = t.slice(0, begin, end);
        part.obs.instruction_words = batch.obs.instruction_words.slice(0, begin, end);
        part.actions = batch.actions.slice(0, begin, end);
        part.mask = batch.mask.slice(0, begin, end);
        at::Generator gen = at::detail::createCPUGenerator(21);
        if (graph_free) {
          total += objective_gradient(policy, objective, part, config, gen, &shard).loss.item<double>();
          const std::vector<torch::Tensor> g = gradients(policy);
          if (sum.empty()) {
            sum = g;
          } else {
            for (size_t i = 0; i < g.size(); ++i) sum[i] = sum[i] + g[i];
          }
        } else {
          ObjectiveLoss loss = objective_loss(policy, objective, part, config, gen, &shard);
          loss.loss.backward();
          total += loss.loss.item<double>();
        }
      }
      return std::make_pair(total, graph_free ? sum : gradients(policy));
    };
    const auto [ref_total, ref_grads] = shares(ref_config, false);
    for (const bool graph_free : {false, true}) {
      const std::string what = objective_name(objective) + " in two shares" + (graph_free ? ", graph-free" : "");
      const auto [fused_total, fused_grads] = shares(fused_config, graph_free);
      EXPECT_NEAR(fused_total, ref_total, 1e-5 * ref_total) << what;
      expect_close_gradients(fused_grads, ref_grads, what);
    }
  }
}

TEST(FusedPolicy, SamplerGivesTheReferenceChunksForEveryRuleAndDepth) {
  torch::set_num_threads(1);
  GuidanceRule none, pos, facd;
  pos.kind = GuidanceKind::kPositive;
  pos.eta = 2.5;
  facd.kind = GuidanceKind::kFacd;
  facd.eta_plus = 1.5;
  facd.eta_minus = 0.8;
  for (const std::vector<int64_t>& hidden : {std::vector<int64_t>{}, {64}, {64, 32, 48}, {256, 256}}) {
    PolicyConfig ref_config = config_for(PolicyObjective::kFacd, false), fused_config = ref_config;
    ref_config.hidden = fused_config.hidden = hidden;
    fused_config.fused_kernels = true;
    FlowPolicy reference = policy_of(ref_config, 4), fused = policy_of(fused_config, 4);
    for (const int64_t n : {1, 7}) {
      const PolicyBatch batch = random_batch(n, ref_config, 6);
      torch::Tensor noise = torch::randn({n, ref_config.chunk_len, ref_config.action_dim});
      for (const GuidanceRule& rule : {none, pos, facd}) {
        const std::string what = "hidden layers " + std::to_string(hidden.size()) + ", rows " + std::to_string(n) +
                                 ", rule " + guidance_name(rule.kind);
        torch::Tensor want = reference->act_from_noise(batch.obs, noise, rule, 9);
        torch::Tensor got = fused->act_from_noise(batch.obs, noise, rule, 9);
        ASSERT_EQ(got.sizes(), want.sizes()) << what;
        EXPECT_TRUE(torch::allclose(got, want, 1e-4, 1e-5))
            << what << ": max difference " << (got - want).abs().max().item<double>();
        // The same call again: the same bits.
        EXPECT_TRUE(torch::equal(fused->act_from_noise(batch.obs, noise, rule, 9), got)) << what;
      }
    }
  }
}

}  // namespace
}  // namespace pace

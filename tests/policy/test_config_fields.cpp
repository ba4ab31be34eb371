// Config fields listed once (core/config_fields.h): the TOML keys and the JSON keys of the
// critic's and the policy's configs are the same list, a TOML -> struct -> JSON -> struct trip
// keeps every value, `--init` keeps every architecture field, [credit] has its own overlay,
// and a trained policy's default guidance follows its objective.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>
#include <tuple>
#include <vector>

#include "core/config.h"
#include "core/error.h"
#include "credit/credit_labels.h"
#include "critic/critic_config.h"
#include "policy/policy_config.h"

namespace pace {
namespace {

using nlohmann::json;

// A TOML [section] that sets every key of `j` to its value (null values, such as a NaN, are left out).
std::string toml_of(const std::string& section, const json& j) {
  std::string text = "[" + section + "]\n";
  for (const auto& [key, value] : j.items()) {
    if (value.is_null()) continue;
    text += key + " = " + value.dump() + "\n";  // JSON scalars and arrays are valid TOML values
  }
  return text;
}

template <class Config>
Config overlay_of(const std::string& text, const std::string& section) {
  ConfigDocument doc = ConfigDocument::from_string(text, "fields.toml");
  ConfigSection s = doc.section(section);
  Config c;
  c.overlay(s);
  doc.finish();
  return c;
}

TEST(ConfigFields, PolicyTomlJsonRoundTripKeepsEveryValue) {
  const std::string text = R"([policy]
objective = "facd"
obs_keys = ["state"]
instruction = false
vector_hidden = 24
max_words = 9
obs_dim = 48
chunk_len = 8
hidden = [64, 32]
execute_steps = 3
drop_prob = 0.25
guidance = "prcfg"
eta = 1.5
eta_minus = 0.75
steps = 77
lr = 0.002
lr_schedule = "constant"
warmup_steps = 12
ema_decay = 0.995
unconditional_set = "successes"
seed = 5
fused_kernels = true
)";
  const PolicyConfig c = overlay_of<PolicyConfig>(text, "policy");
  EXPECT_EQ(c.objective, PolicyObjective::kFacd);
  EXPECT_EQ(c.encoder.obs_keys, std::vector<std::string>{"state"});
  EXPECT_FALSE(c.encoder.instruction);
  EXPECT_EQ(c.encoder.vector_hidden, 24);
  EXPECT_EQ(c.encoder.max_words, 9);
  EXPECT_EQ(c.obs_dim, 48);
  EXPECT_EQ(c.hidden, (std::vector<int64_t>{64, 32}));
  EXPECT_EQ(c.guidance.kind, GuidanceKind::kPositive);
  EXPECT_DOUBLE_EQ(c.guidance.eta_minus, 0.75);
  const PolicyConfig back = PolicyConfig::from_json(c.to_json());
  EXPECT_EQ(back.to_json(), c.to_json());
  EXPECT_EQ(back.encoder.vector_hidden, 24);
  EXPECT_EQ(back.steps, 77);
  EXPECT_DOUBLE_EQ(back.lr, 0.002);
  EXPECT_EQ(back.lr_schedule, nn::LrSchedule::kConstant);
  EXPECT_EQ(back.warmup_steps, 12);
  EXPECT_DOUBLE_EQ(back.ema_decay, 0.995);
  EXPECT_EQ(back.seed, 5);
  EXPECT_EQ(back.unconditional_set, UnconditionalSet::kSuccesses);
  EXPECT_TRUE(back.fused_kernels);
}

TEST(ConfigFields, APolicyCheckpointFromBeforeSchedulesReadsAsAConstantRate) {
  // Checkpoints written before lr_schedule, warmup_steps, lr_min_ratio and ema_decay existed
  // were trained at a constant rate on their last iterate, whatever today's defaults are.
  json j = json::parse(PolicyConfig{}.to_json());
  for (const char* key : {"lr_schedule", "warmup_steps", "lr_min_ratio", "ema_decay"}) j.erase(key);
  const PolicyConfig old = PolicyConfig::from_json(j.dump());
  EXPECT_EQ(old.lr_schedule, nn::LrSchedule::kConstant);
  EXPECT_EQ(old.warmup_steps, 0);
  EXPECT_DOUBLE_EQ(old.ema_decay, 0.0);
  EXPECT_EQ(PolicyConfig{}.lr_schedule, nn::LrSchedule::kCosine);
  // A checkpoint from before the unconditional set was a choice learnt it from every frame.
  json s = json::parse([] {
    PolicyConfig c;
    c.unconditional_set = UnconditionalSet::kSuccesses;
    return c.to_json();
  }());
  s.erase("unconditional_set");
  EXPECT_EQ(PolicyConfig::from_json(s.dump()).unconditional_set, UnconditionalSet::kAll);
  // A checkpoint from before the fused kernels samples on the autograd path it was trained on.
  json f = json::parse([] {
    PolicyConfig c;
    c.fused_kernels = true;
    return c.to_json();
  }());
  f.erase("fused_kernels");
  EXPECT_FALSE(PolicyConfig::from_json(f.dump()).fused_kernels);
  // Any other missing key is still an error.
  j.erase("hidden");
  EXPECT_THROW(PolicyConfig::from_json(j.dump()), Error);
}

TEST(ConfigFields, TomlKeysAreTheJsonKeys) {
  // Every key a checkpoint stores is a key the config file accepts (and reads back to the
  // same JSON), so the two lists cannot drift apart.
  PolicyConfig p;
  p.encoder.key_embed = 40;
  p.condition_embed_dim = 12;
  const PolicyConfig p2 = overlay_of<PolicyConfig>(toml_of("policy", json::parse(p.to_json())), "policy");
  EXPECT_EQ(p2.to_json(), p.to_json());
  CriticConfig c;
  c.encoder.image_channels = 8;
  c.window_radius = 3;
  c.variant = CriticVariant::kNoMotion;
  const CriticConfig c2 = overlay_of<CriticConfig>(toml_of("critic", json::parse(c.to_json())), "critic");
  EXPECT_EQ(c2.to_json(), c.to_json());
  EXPECT_EQ(CriticConfig::from_json(c.to_json()).to_json(), c.to_json());
  // The shared encoder fields have the same keys in both.
  for (const char* key : {"obs_keys", "instruction", "vector_hidden", "key_embed", "image_channels",
                          "instruction_vocab", "instruction_dim", "max_words"}) {
    EXPECT_TRUE(json::parse(p.to_json()).contains(key)) << key;
    EXPECT_TRUE(json::parse(c.to_json()).contains(key)) << key;
  }
}

TEST(ConfigFields, UnknownKeysAndBadValuesNameFileAndKey) {
  auto error_of = [](const std::string& text, const std::string& section) -> std::string {
    try {
      if (section == "policy") overlay_of<PolicyConfig>(text, section);
      if (section == "critic") overlay_of<CriticConfig>(text, section);
      if (section == "credit") overlay_of<CreditConfig>(text, section);
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  };
  for (const auto& [text, section, key] : std::vector<std::tuple<std::string, std::string, std::string>>{
           {"[policy]\nobs_dimm = 3\n", "policy", "policy.obs_dimm"},
           {"[policy]\nvector_hidden = 0\n", "policy", "policy.vector_hidden"},
           {"[policy]\ndrop_prob = 1.0\n", "policy", "policy.drop_prob"},
           {"[critic]\nkey_embed = -1\n", "critic", "critic.key_embed"},
           {"[critic]\ngamma = 0.0\n", "critic", "critic.gamma"},
           {"[credit]\nhorizon = 0\n", "credit", "credit.horizon"},
           {"[credit]\nq_pos = 1.0\n", "credit", "credit.q_pos"},
           {"[credit]\nrho_fial = 0.1\n", "credit", "credit.rho_fial"},
       }) {
    const std::string e = error_of(text, section);
    EXPECT_NE(e.find(key), std::string::npos) << text << " -> " << e;
    EXPECT_NE(e.find("fields.toml"), std::string::npos) << text << " -> " << e;
  }
}

TEST(ConfigFields, CreditOverlayReadsItsSection) {
  const CreditConfig c =
      overlay_of<CreditConfig>("[credit]\nhorizon = 4\nq_pos = 0.2\ndemos_positive = false\n", "credit");
  EXPECT_EQ(c.horizon, 4);
  EXPECT_DOUBLE_EQ(c.q_pos, 0.2);
  EXPECT_DOUBLE_EQ(c.q_neg, CreditConfig{}.q_neg);
  EXPECT_FALSE(c.demos_positive);
}

TEST(ConfigFields, InitKeepsEveryArchitectureField) {
  // Change every field: the architecture ones must come from `from`, the others stay.
  PolicyConfig from;
  from.encoder.obs_keys = {"proprio"};
  from.encoder.instruction = false;
  from.encoder.vector_hidden = 11;
  from.encoder.key_embed = 12;
  from.encoder.image_channels = 13;
  from.encoder.instruction_vocab = 14;
  from.encoder.instruction_dim = 15;
  from.encoder.max_words = 16 + 1;
  from.obs_dim = 18;
  from.chunk_len = 4;
  from.action_dim = 7;
  from.time_embed_dim = 20;
  from.condition_embed_dim = 21;
  from.hidden = {22, 23};
  from.steps = 999;
  from.freeze_encoder = true;
  PolicyConfig into;
  into.steps = 5;
  into.lr = 0.5;
  into.execute_steps = 5;
  into.keep_architecture_of(from);
  const json arch_from = config_fields::fields_to_json(from, config_fields::kArchitecture);
  EXPECT_EQ(config_fields::fields_to_json(into, config_fields::kArchitecture), arch_from);
  // Every field flagged kArchitecture, present and future, is in that comparison.
  EXPECT_GE(arch_from.size(), 14u);
  EXPECT_TRUE(arch_from.contains("max_words"));
  EXPECT_TRUE(arch_from.contains("hidden"));
  EXPECT_FALSE(arch_from.contains("steps"));
  EXPECT_EQ(into.steps, 5);  // training settings are the request's
  EXPECT_DOUBLE_EQ(into.lr, 0.5);
  EXPECT_FALSE(into.freeze_encoder);
  EXPECT_EQ(into.execute_steps, 4);  // clamped to the kept chunk length
}

TEST(Guidance, DefaultFollowsTheObjective) {
  GuidanceRule weights;
  weights.kind = GuidanceKind::kNone;  // what `pace policy train --objective facd` stored
  weights.eta = 1.5;
  weights.eta_plus = 2.0;
  weights.eta_minus = 0.25;
  EXPECT_EQ(guidance_for(PolicyObjective::kFacd, weights).kind, GuidanceKind::kFacd);
  EXPECT_EQ(guidance_for(PolicyObjective::kPrcfg, weights).kind, GuidanceKind::kPositive);
  EXPECT_EQ(guidance_for(PolicyObjective::kRecap, weights).kind, GuidanceKind::kPositive);
  EXPECT_EQ(guidance_for(PolicyObjective::kSft, weights).kind, GuidanceKind::kNone);
  EXPECT_DOUBLE_EQ(guidance_for(PolicyObjective::kFacd, weights).eta_plus, 2.0);  // weights kept
  EXPECT_EQ(guidance_text(guidance_for(PolicyObjective::kFacd, weights)), "facd (eta_plus 2, eta_minus 0.25)");
  EXPECT_EQ(guidance_text(guidance_for(PolicyObjective::kPrcfg, weights)), "prcfg (eta 1.5)");
  EXPECT_EQ(guidance_text(guidance_for(PolicyObjective::kSft, weights)), "none");
  // An explicit --guidance still overrides.
  GuidanceOverrides o;
  o.kind = "none";
  EXPECT_EQ(override_guidance(guidance_for(PolicyObjective::kFacd, weights), o, "p.pt").kind, GuidanceKind::kNone);
}

}  // namespace
}  // namespace pace

#include "policy/policy_config.h"

#include <nlohmann/json.hpp>

#include "core/enum_names.h"
#include "core/error.h"

namespace pace {

namespace {
const EnumNames<PolicyObjective> kObjectiveNames = {
    {PolicyObjective::kSft, "sft"},
    {PolicyObjective::kPrcfg, "prcfg"},
    {PolicyObjective::kFacd, "facd"},
    {PolicyObjective::kRecap, "recap"},
};
const EnumNames<GuidanceKind> kGuidanceNames = {
    {GuidanceKind::kNone, "none"},
    {GuidanceKind::kPositive, "prcfg"},
    {GuidanceKind::kFacd, "facd"},
};
}  // namespace

std::string objective_name(PolicyObjective objective) { return enum_name(kObjectiveNames, objective); }

PolicyObjective parse_objective(const std::string& name) {
  return parse_enum_name(kObjectiveNames, name, "policy objective", "objective");
}

bool objective_needs_labels(PolicyObjective objective) { return objective != PolicyObjective::kSft; }

std::string guidance_name(GuidanceKind kind) { return enum_name(kGuidanceNames, kind); }

GuidanceKind parse_guidance(const std::string& name) {
  // ReCAP guides toward the positive indicator only: the rule of eq (15).
  if (name == "recap") return GuidanceKind::kPositive;
  return parse_enum_name(kGuidanceNames, name, "guidance", "guidance", "recap");
}

GuidanceRule override_guidance(GuidanceRule rule, const GuidanceOverrides& overrides, const std::string& checkpoint) {
  if (!overrides.kind.empty()) rule.kind = parse_guidance(overrides.kind);
  if (overrides.eta) rule.eta = *overrides.eta;
  if (overrides.eta_plus) rule.eta_plus = *overrides.eta_plus;
  if (overrides.eta_minus) rule.eta_minus = *overrides.eta_minus;
  if (!(rule.eta >= 0) || !(rule.eta_plus >= 0) || !(rule.eta_minus >= 0)) {
    throw Error("guidance weights must be >= 0", {checkpoint, "", "--eta"});
  }
  return rule;
}

std::string ConditionBranches::to_string() const {
  std::string s;
  if (none) s += "none";
  if (positive) s += std::string(s.empty() ? "" : ",") + "positive";
  if (negative) s += std::string(s.empty() ? "" : ",") + "negative";
  return s;
}

ConditionBranches ConditionBranches::from_string(const std::string& text) {
  ConditionBranches b;
  size_t start = 0;
  while (start <= text.size() && !text.empty()) {
    const size_t comma = text.find(',', start);
    const std::string part = text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (part == "none") {
      b.none = true;
    } else if (part == "positive") {
      b.positive = true;
    } else if (part == "negative") {
      b.negative = true;
    } else {
      throw Error("unknown condition branch '" + part + "'", {"", "", "trained_branches"});
    }
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return b;
}

ConditionBranches trained_branches(PolicyObjective objective) {
  switch (objective) {
    case PolicyObjective::kSft:
      return {true, false, false};
    case PolicyObjective::kPrcfg:
      return {true, true, false};
    case PolicyObjective::kFacd:
    case PolicyObjective::kRecap:
      return {true, true, true};
  }
  return {};
}

ConditionBranches needed_branches(GuidanceKind kind) {
  switch (kind) {
    case GuidanceKind::kNone:
      return {true, false, false};
    case GuidanceKind::kPositive:
      return {true, true, false};
    case GuidanceKind::kFacd:
      return {true, true, true};
  }
  return {};
}

void check_guidance_supported(const ConditionBranches& trained, const GuidanceRule& rule, const std::string& checkpoint) {
  const ConditionBranches need = needed_branches(rule.kind);
  const bool ok = (!need.none || trained.none) && (!need.positive || trained.positive) && (!need.negative || trained.negative);
  if (!ok) {
    throw Error("guidance '" + guidance_name(rule.kind) + "' needs the branches {" + need.to_string() +
                    "} but the policy was trained with {" + trained.to_string() + "}",
                {checkpoint, "", "guidance"});
  }
}

void PolicyConfig::overlay(ConfigSection& s) {
  std::string objective_text = objective_name(objective);
  s.read("objective", objective_text);
  objective = parse_objective(objective_text);
  s.read("obs_keys", obs_keys);
  s.read("instruction", instruction);
  s.read_positive("obs_dim", obs_dim);
  s.read_positive("vector_hidden", vector_hidden);
  s.read_positive("key_embed", key_embed);
  s.read_positive("image_channels", image_channels);
  s.read_positive("instruction_vocab", instruction_vocab);
  s.read_positive("instruction_dim", instruction_dim);
  s.read_positive("max_words", max_words);
  s.read("freeze_encoder", freeze_encoder);
  s.read_positive("chunk_len", chunk_len);
  s.read_positive("action_dim", action_dim);
  s.read_positive("time_embed_dim", time_embed_dim);
  s.read_positive("condition_embed_dim", condition_embed_dim);
  s.read("hidden", hidden);
  s.read_positive("flow_steps", flow_steps);
  s.read_positive("execute_steps", execute_steps);
  s.read_in_range("beta_pos", beta_pos, 0.0, 1e6);
  s.read_in_range("drop_prob", drop_prob, 0.0, 1.0, false, true);
  s.read_in_range("facd_w", facd_w, 0.0, 1e6);
  std::string guidance_text = guidance_name(guidance.kind);
  s.read("guidance", guidance_text);
  guidance.kind = parse_guidance(guidance_text);
  s.read_in_range("eta", guidance.eta, 0.0, 1e3);
  s.read_in_range("eta_plus", guidance.eta_plus, 0.0, 1e3);
  s.read_in_range("eta_minus", guidance.eta_minus, 0.0, 1e3);
  s.read_positive("steps", steps);
  s.read_positive("batch_size", batch_size);
  s.read_positive("lr", lr);
  s.read_in_range("weight_decay", weight_decay, 0.0, 1e3);
  s.read_in_range("grad_clip", grad_clip, 0.0, 1e9);
  s.read("seed", seed);
  s.read_positive("threads", threads);
  s.finish();
  validate();
}

void PolicyConfig::validate() const {
  auto fail = [](const std::string& key, const std::string& why) { throw Error(why, {"", "", "policy." + key}); };
  if (time_embed_dim % 2 != 0) fail("time_embed_dim", "time_embed_dim must be even (half sines, half cosines)");
  for (int64_t h : hidden) {
    if (h <= 0) fail("hidden", "hidden widths must be positive");
  }
  if (execute_steps > chunk_len) fail("execute_steps", "execute_steps cannot exceed chunk_len");
  if (chunk_len <= 0 || action_dim <= 0 || flow_steps <= 0 || steps <= 0 || batch_size <= 0) {
    fail("chunk_len", "sizes must be positive");
  }
  if (!(drop_prob >= 0.0 && drop_prob < 1.0)) fail("drop_prob", "drop_prob must be in [0, 1)");
}

std::string PolicyConfig::to_json() const {
  nlohmann::json j;
  j["objective"] = objective_name(objective);
  j["obs_keys"] = obs_keys;
  j["instruction"] = instruction;
  j["obs_dim"] = obs_dim;
  j["vector_hidden"] = vector_hidden;
  j["key_embed"] = key_embed;
  j["image_channels"] = image_channels;
  j["instruction_vocab"] = instruction_vocab;
  j["instruction_dim"] = instruction_dim;
  j["max_words"] = max_words;
  j["freeze_encoder"] = freeze_encoder;
  j["chunk_len"] = chunk_len;
  j["action_dim"] = action_dim;
  j["time_embed_dim"] = time_embed_dim;
  j["condition_embed_dim"] = condition_embed_dim;
  j["hidden"] = hidden;
  j["flow_steps"] = flow_steps;
  j["execute_steps"] = execute_steps;
  j["beta_pos"] = beta_pos;
  j["drop_prob"] = drop_prob;
  j["facd_w"] = facd_w;
  j["guidance"] = guidance_name(guidance.kind);
  j["eta"] = guidance.eta;
  j["eta_plus"] = guidance.eta_plus;
  j["eta_minus"] = guidance.eta_minus;
  j["steps"] = steps;
  j["batch_size"] = batch_size;
  j["lr"] = lr;
  j["weight_decay"] = weight_decay;
  j["grad_clip"] = grad_clip;
  j["seed"] = seed;
  j["threads"] = threads;
  return j.dump();
}

PolicyConfig PolicyConfig::from_json(const std::string& json) {
  PolicyConfig c;
  try {
    auto j = nlohmann::json::parse(json);
    c.objective = parse_objective(j.at("objective").get<std::string>());
    c.obs_keys = j.at("obs_keys").get<std::vector<std::string>>();
    c.instruction = j.at("instruction").get<bool>();
    c.obs_dim = j.at("obs_dim").get<int>();
    c.vector_hidden = j.at("vector_hidden").get<int>();
    c.key_embed = j.at("key_embed").get<int>();
    c.image_channels = j.at("image_channels").get<int>();
    c.instruction_vocab = j.at("instruction_vocab").get<int>();
    c.instruction_dim = j.at("instruction_dim").get<int>();
    c.max_words = j.at("max_words").get<int>();
    c.freeze_encoder = j.at("freeze_encoder").get<bool>();
    c.chunk_len = j.at("chunk_len").get<int>();
    c.action_dim = j.at("action_dim").get<int>();
    c.time_embed_dim = j.at("time_embed_dim").get<int>();
    c.condition_embed_dim = j.at("condition_embed_dim").get<int>();
    c.hidden = j.at("hidden").get<std::vector<int64_t>>();
    c.flow_steps = j.at("flow_steps").get<int>();
    c.execute_steps = j.at("execute_steps").get<int>();
    c.beta_pos = j.at("beta_pos").get<double>();
    c.drop_prob = j.at("drop_prob").get<double>();
    c.facd_w = j.at("facd_w").get<double>();
    c.guidance.kind = parse_guidance(j.at("guidance").get<std::string>());
    c.guidance.eta = j.at("eta").get<double>();
    c.guidance.eta_plus = j.at("eta_plus").get<double>();
    c.guidance.eta_minus = j.at("eta_minus").get<double>();
    c.steps = j.at("steps").get<int>();
    c.batch_size = j.at("batch_size").get<int>();
    c.lr = j.at("lr").get<double>();
    c.weight_decay = j.at("weight_decay").get<double>();
    c.grad_clip = j.at("grad_clip").get<double>();
    c.seed = j.at("seed").get<int64_t>();
    c.threads = j.at("threads").get<int>();
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("policy config JSON is malformed: ") + e.what(), {"", "", "pace_config"});
  }
  return c;
}

}  // namespace pace

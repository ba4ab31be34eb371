#include "policy/policy_config.h"

#include <cstdio>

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
const EnumNames<UnconditionalSet> kUnconditionalSetNames = {
    {UnconditionalSet::kAll, "all"},
    {UnconditionalSet::kSuccesses, "successes"},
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

std::string unconditional_set_name(UnconditionalSet set) { return enum_name(kUnconditionalSetNames, set); }

UnconditionalSet parse_unconditional_set(const std::string& name) {
  return parse_enum_name(kUnconditionalSetNames, name, "unconditional set", "unconditional_set");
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
  const std::pair<const char*, double> weights[] = {
      {"--eta", rule.eta}, {"--eta-plus", rule.eta_plus}, {"--eta-minus", rule.eta_minus}};
  for (const auto& [flag, w] : weights) {
    if (!(w >= 0.0 && w <= kMaxGuidanceWeight)) {
      throw Error(std::string("guidance weights must be in [0, ") + std::to_string(static_cast<int>(kMaxGuidanceWeight)) +
                      "], " + flag + " is " + std::to_string(w),
                  {checkpoint, "", flag});
    }
  }
  return rule;
}

GuidanceRule guidance_for(PolicyObjective objective, const GuidanceRule& weights) {
  GuidanceRule rule = weights;
  switch (objective) {
    case PolicyObjective::kSft:
      rule.kind = GuidanceKind::kNone;
      break;
    case PolicyObjective::kPrcfg:
    case PolicyObjective::kRecap:
      rule.kind = GuidanceKind::kPositive;
      break;
    case PolicyObjective::kFacd:
      rule.kind = GuidanceKind::kFacd;
      break;
  }
  return rule;
}

std::string guidance_text(const GuidanceRule& rule) {
  char buf[96];
  switch (rule.kind) {
    case GuidanceKind::kNone:
      return "none";
    case GuidanceKind::kPositive:
      std::snprintf(buf, sizeof buf, "prcfg (eta %g)", rule.eta);
      return buf;
    case GuidanceKind::kFacd:
      std::snprintf(buf, sizeof buf, "facd (eta_plus %g, eta_minus %g)", rule.eta_plus, rule.eta_minus);
      return buf;
  }
  return guidance_name(rule.kind);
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

void check_guidance_supported(const ConditionBranches& trained, const GuidanceRule& rule,
                              const std::string& checkpoint) {
  const ConditionBranches need = needed_branches(rule.kind);
  const bool ok =
      (!need.none || trained.none) && (!need.positive || trained.positive) && (!need.negative || trained.negative);
  if (!ok) {
    throw Error("guidance '" + guidance_name(rule.kind) + "' needs the branches {" + need.to_string() +
                    "} but the policy was trained with {" + trained.to_string() + "}",
                {checkpoint, "", "guidance"});
  }
}

void PolicyConfig::overlay(ConfigSection& s) {
  config_fields::TomlOverlay overlay(s);
  fields(overlay);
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

std::string PolicyConfig::to_json() const { return config_fields::fields_to_json(*this).dump(); }

PolicyConfig PolicyConfig::from_json(const std::string& json) {
  PolicyConfig c;
  try {
    nlohmann::json j = nlohmann::json::parse(json);
    // Training-only keys added after checkpoints were first written: a checkpoint without
    // them was trained at a constant rate and keeps its last iterate.
    const nlohmann::json before_schedules = {
        {"lr_schedule", "constant"}, {"warmup_steps", 0}, {"lr_min_ratio", 0.1}, {"ema_decay", 0.0},
        {"demo_fraction", 0.0},
        // Trained before thin branches fell back: it had no fallback.
        {"min_branch_fraction", 0.0},
        // Trained before the unconditional set was a choice: on every frame (the paper).
        {"unconditional_set", "all"},
        // Trained before the unconditional term could have a batch of its own: it had none.
        {"unconditional_batch", 0},
        {"unconditional_first_steps", 0},
        // Written before the fused kernels: LibTorch's autograd path, as it was trained and sampled.
        {"fused_kernels", false}};
    for (const auto& [key, value] : before_schedules.items()) {
      if (j.is_object() && !j.contains(key)) j[key] = value;
    }
    config_fields::fields_from_json(c, j);
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("policy config JSON is malformed: ") + e.what(), {"", "", "pace_config"});
  }
  return c;
}

void PolicyConfig::keep_architecture_of(const PolicyConfig& from) {
  config_fields::copy_fields(from, *this, config_fields::kArchitecture);
  if (execute_steps > chunk_len) execute_steps = chunk_len;
}

}  // namespace pace

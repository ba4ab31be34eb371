#pragma once
// Settings of the flow-matching action-chunk policy (paper eq (11)-(17)) and of its training:
// a plain struct with defaults, a TOML overlay (section [policy]) and JSON for checkpoints.
// Torch-free, so the CLI and the loop can read and check it without LibTorch.
//
// Size cuts: the paper's policy is pi0.5 (a VLA); here a 64-wide observation encoder
// (src/nn/) and a 2 x 256 velocity MLP over a 10 x 7 action chunk train on a CPU in minutes.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/config.h"

namespace pace {

// The training objective of one distillation round.
enum class PolicyObjective {
  kSft,    // eq (12) with g = none on all data
  kPrcfg,  // eq (14): unconditional term + beta_pos * positive term on the task-wise positive set
  kFacd,   // eq (16): conditions dropped to none with probability p_drop, w = 1
  kRecap,  // ReCAP baseline: binary positive / negative indicator, condition dropout, one term
};
std::string objective_name(PolicyObjective objective);
PolicyObjective parse_objective(const std::string& name);  // pace::Error listing the valid names
bool objective_needs_labels(PolicyObjective objective);     // everything but sft

// Guidance at sampling time.
enum class GuidanceKind {
  kNone,      // v = v_unc
  kPositive,  // eq (15): v = v_unc + eta (v_pos - v_unc)   (PR-CFG and ReCAP)
  kFacd,      // eq (17): v = v_unc + eta_plus (v_pos - v_unc) - eta_minus (v_neg - v_unc)
};
std::string guidance_name(GuidanceKind kind);    // "none", "prcfg", "facd"
GuidanceKind parse_guidance(const std::string& name);  // accepts "recap" as kPositive too

struct GuidanceRule {
  GuidanceKind kind = GuidanceKind::kNone;
  double eta = 1.0;        // eq (15)
  double eta_plus = 1.0;   // eq (17)
  double eta_minus = 0.5;  // eq (17); the paper does not state its value, this default is ours
};

// Condition branches g of v_theta, a bit set over {none, positive, negative}.
// Command-line overrides of a policy's stored guidance: empty / absent fields keep the
// stored value. Used by `pace policy eval` and `pace sim collect --policy`.
struct GuidanceOverrides {
  std::string kind;  // "", "none", "prcfg", "facd", "recap"
  std::optional<double> eta, eta_plus, eta_minus;
};
// Applies them; a negative weight is a pace::Error naming `checkpoint` and --eta.
GuidanceRule override_guidance(GuidanceRule rule, const GuidanceOverrides& overrides, const std::string& checkpoint);

struct ConditionBranches {
  bool none = false;
  bool positive = false;
  bool negative = false;
  // "none,positive" etc. and back.
  std::string to_string() const;
  static ConditionBranches from_string(const std::string& text);
};
// The branches an objective trains (sft: none; prcfg: none, positive; facd and recap: all).
ConditionBranches trained_branches(PolicyObjective objective);
// The branches a guidance rule evaluates, in the order they are stacked in the batch.
ConditionBranches needed_branches(GuidanceKind kind);
// pace::Error naming `checkpoint` when the rule needs a branch that was never trained
// (e.g. FACD guidance on a PR-CFG policy).
void check_guidance_supported(const ConditionBranches& trained, const GuidanceRule& rule, const std::string& checkpoint);

struct PolicyConfig {
  PolicyObjective objective = PolicyObjective::kSft;

  // Observation encoder (src/nn/observation_encoder.h), same kind as the critic's.
  std::vector<std::string> obs_keys;  // empty: every observation key of the data
  bool instruction = true;
  int obs_dim = 64;            // encoder output width
  int vector_hidden = 64;
  int key_embed = 64;
  int image_channels = 32;
  int instruction_vocab = 1024;
  int instruction_dim = 16;
  int max_words = 16;
  bool freeze_encoder = false;  // the paper freezes the VLA backbone after the first round

  // v_theta.
  int chunk_len = 10;          // actions per chunk (pi0.5 LIBERO's horizon, PEERS.md)
  int action_dim = 7;
  int time_embed_dim = 32;     // sinusoidal embedding of tau
  int condition_embed_dim = 16;  // learned embedding of g
  std::vector<int64_t> hidden = {256, 256};
  int flow_steps = 10;         // K Euler steps from tau = 0 to 1 (openpi and RLinf use 10)
  int execute_steps = 5;       // open-loop steps before replanning (openpi's LIBERO setting)

  // Objectives.
  double beta_pos = 1.0;       // eq (14); the paper does not state it
  double drop_prob = 0.3;      // eq (16) and ReCAP's condition dropout (RLinf's code: 0.3)
  double facd_w = 1.0;         // eq (16)

  // Guidance defaults stored with the policy (the CLI may override them).
  GuidanceRule guidance;

  // Training.
  int steps = 2000;            // optimiser steps
  int batch_size = 256;        // chunks per step
  double lr = 1e-3;            // AdamW
  double weight_decay = 1e-4;
  double grad_clip = 1.0;      // max gradient norm, 0 = off
  int64_t seed = 0;
  int threads = 1;

  // Reads [policy]; unknown keys and out-of-range values are pace::Errors naming the key.
  void overlay(ConfigSection& section);
  void validate() const;
  std::string to_json() const;
  static PolicyConfig from_json(const std::string& json);
};

}  // namespace pace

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
#include "core/config_fields.h"
#include "nn/encoder_config.h"
#include "nn/lr_schedule.h"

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

// The frames the unconditional term of eq (14) and (16) learns from. The paper: every frame of
// D (demos + Delta_R), failures included, so the branch that guidance starts from (and the
// whole policy at eta 0) imitates the failures too. "successes": the frames of demonstrations
// and successful rollouts only, Filtered BC's data; the conditional terms still see every
// labelled frame (a deviation, measured in docs/experiments.md, 2026-12-24).
enum class UnconditionalSet {
  kAll,        // the paper's E_{i~D}
  kSuccesses,  // E_{i~D, episode of i succeeded}
};
std::string unconditional_set_name(UnconditionalSet set);
UnconditionalSet parse_unconditional_set(const std::string& name);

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
// The largest guidance weight a config or a command line may set (eq (15) / (17)).
inline constexpr double kMaxGuidanceWeight = 1e3;

struct GuidanceOverrides {
  std::string kind;  // "", "none", "prcfg", "facd", "recap"
  std::optional<double> eta, eta_plus, eta_minus;
};
// Applies them; a weight outside [0, kMaxGuidanceWeight] (the config's range) is a pace::Error
// naming `checkpoint` and the flag.
GuidanceRule override_guidance(GuidanceRule rule, const GuidanceOverrides& overrides, const std::string& checkpoint);

// The guidance a policy trained with `objective` is sampled with (sft: none; prcfg and recap:
// eq (15); facd: eq (17)), with the eta weights of `weights`. The one rule for the loop,
// `pace policy eval` and `pace sim collect --policy`; an explicit --guidance overrides it.
GuidanceRule guidance_for(PolicyObjective objective, const GuidanceRule& weights);
// "facd (eta_plus 1, eta_minus 0.5)", "prcfg (eta 1)", "none": what a command reports it used.
std::string guidance_text(const GuidanceRule& rule);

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
void check_guidance_supported(const ConditionBranches& trained, const GuidanceRule& rule,
                              const std::string& checkpoint);

struct PolicyConfig {
  PolicyObjective objective = PolicyObjective::kSft;

  // Observation encoder (src/nn/observation_encoder.h), same kind as the critic's.
  nn::EncoderConfig encoder;
  int obs_dim = 64;             // encoder output width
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
  UnconditionalSet unconditional_set = UnconditionalSet::kAll;  // see UnconditionalSet
  // PR-CFG's and FACD's unconditional term on a batch of its own: 0 (the paper) takes its rows
  // from the one batch the conditional terms read (with "successes", only that batch's
  // successful rows: about 60% of it on a round's Delta_R, whose failures run to the time
  // limit); > 0 draws this many more chunk starts per step from `unconditional_set`'s frames
  // for it alone, as many rows of successes per step as Filtered BC's batch. A deviation, for
  // the gap between PACE's unconditional branch and Filtered BC on the same successes
  // (docs/experiments.md, 2026-12-24).
  int unconditional_batch = 0;
  // PR-CFG's and FACD's first this many optimiser steps train the unconditional term alone (the
  // conditional terms' weights beta_pos and facd_w at 0), Filtered BC on the same data, before
  // the conditional terms join: the branches are then learned on top of a v_unc that already
  // clones the successes. 0 (the paper): every step trains every term. A deviation, measured
  // in docs/experiments.md (2026-12-24).
  int unconditional_first_steps = 0;
  // A condition branch (positive, negative) with fewer frames than this fraction of the
  // training frames is not trained: FACD falls back to PR-CFG, PR-CFG to SFT (policy.cpp).
  double min_branch_fraction = 0.01;

  // Guidance weights stored with the policy (the CLI may override them). The kind a trained
  // policy is sampled with follows its objective (guidance_for); `kind` is kept for the record.
  GuidanceRule guidance;

  // Training.
  int steps = 2000;            // optimiser steps
  int batch_size = 256;        // chunks per step
  double lr = 1e-3;            // AdamW
  // The rate over the run (nn/lr_schedule.h) and the weights kept at its end
  // (nn/weight_average.h); the paper leaves both open, openpi warms up, decays by a cosine
  // and samples an EMA of the weights. Measured (docs/experiments.md, 2026-12-14): 800 more
  // SFT steps on the demo's demos from its round-0 policy, three training seeds, 150 trials
  // each: constant rate 52-69% SR, cosine 74-79%, EMA 0.99 75-79%, both 68-75%.
  nn::LrSchedule lr_schedule = nn::LrSchedule::kCosine;
  int warmup_steps = 0;
  double lr_min_ratio = 0.1;   // the cosine's last rate / lr
  double ema_decay = 0.0;      // 0: the last iterate
  // Share of each batch drawn from demonstration frames when the training set holds both
  // demonstrations and rollouts; 0 draws every frame alike (the paper's E_{i~D}). The paper
  // leaves the mix open; a round's Delta_R can outweigh the demos many times over (a failed
  // rollout is 400 frames), and on this benchmark every use of the rollouts measured so far
  // scored below more demonstration training (docs/experiments.md, 2026-12-14).
  double demo_fraction = 0.0;
  double weight_decay = 1e-4;
  double grad_clip = 1.0;      // max gradient norm, 0 = off
  int64_t seed = 0;
  int threads = 1;  // > 1: in-process shards of every batch (nn/data_parallel_shards.h)
  // Native fused kernels for the velocity MLP and the encoder's state MLPs
  // (nn/fused_mlp.h), the flow-matching loss of eq (12) and the Euler sampler; false runs
  // LibTorch's per-operator autograd graph, the reference. The two agree within float
  // tolerance, not bit for bit (tests/policy/test_fused_policy.cpp). Not architecture: a
  // checkpoint trained either way loads and samples either way; one without the key (written
  // before it existed) samples on the reference path, as it did.
  bool fused_kernels = false;

  // Every field once: the TOML keys of [policy] and the checkpoint's JSON keys, the checks a
  // config file must pass, and which fields are architecture (kept by `--init`).
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("objective", named(objective, objective_name, parse_objective));
    encoder.fields(v);
    v("obs_dim", obs_dim, Positive{}, kArchitecture);
    v("freeze_encoder", freeze_encoder);
    v("chunk_len", chunk_len, Positive{}, kArchitecture);
    v("action_dim", action_dim, Positive{}, kArchitecture);
    v("time_embed_dim", time_embed_dim, Positive{}, kArchitecture);
    v("condition_embed_dim", condition_embed_dim, Positive{}, kArchitecture);
    v("hidden", hidden, Any{}, kArchitecture);
    v("flow_steps", flow_steps, Positive{});
    v("execute_steps", execute_steps, Positive{});
    v("beta_pos", beta_pos, InRange{0.0, 1e6});
    v("drop_prob", drop_prob, InRange{0.0, 1.0, false, true});
    v("facd_w", facd_w, InRange{0.0, 1e6});
    v("unconditional_set", named(unconditional_set, unconditional_set_name, parse_unconditional_set));
    v("unconditional_batch", unconditional_batch, AtLeast{0});
    v("unconditional_first_steps", unconditional_first_steps, AtLeast{0});
    v("min_branch_fraction", min_branch_fraction, InRange{0.0, 1.0});
    v("guidance", named(guidance.kind, guidance_name, parse_guidance));
    v("eta", guidance.eta, InRange{0.0, kMaxGuidanceWeight});
    v("eta_plus", guidance.eta_plus, InRange{0.0, kMaxGuidanceWeight});
    v("eta_minus", guidance.eta_minus, InRange{0.0, kMaxGuidanceWeight});
    v("steps", steps, Positive{});
    v("batch_size", batch_size, Positive{});
    v("lr", lr, Positive{});
    v("lr_schedule", named(lr_schedule, nn::lr_schedule_name, nn::parse_lr_schedule));
    v("warmup_steps", warmup_steps, AtLeast{0});
    v("lr_min_ratio", lr_min_ratio, InRange{0.0, 1.0});
    v("ema_decay", ema_decay, InRange{0.0, 1.0, false, true});
    v("demo_fraction", demo_fraction, InRange{0.0, 1.0, false, true});
    v("weight_decay", weight_decay, InRange{0.0, 1e3});
    v("grad_clip", grad_clip, InRange{0.0, 1e9});
    v("seed", seed);
    v("threads", threads, Positive{});
    v("fused_kernels", fused_kernels);
  }

  // Reads [policy]; unknown keys and out-of-range values are pace::Errors naming the key.
  void overlay(ConfigSection& section);
  void validate() const;
  std::string to_json() const;
  static PolicyConfig from_json(const std::string& json);
  // The architecture fields of `from` replace those of this config: a continued policy keeps
  // its shape (every field flagged kArchitecture in fields()).
  void keep_architecture_of(const PolicyConfig& from);
};

}  // namespace pace

#pragma once
// Settings of the iterative loop (paper, "Iterative loop" and "Experimental Setup"): one TOML
// file with sections [run], [sim], [pretrain], [observations], [features], [critic], [credit],
// [credit_eval], [policy], [router], [eval], [study]. Each section's struct lists its keys once
// in a fields() visitor (core/config_fields.h; [critic], [credit] and [policy] are CriticConfig's,
// CreditConfig's and PolicyConfig's own); the task lists and the checks across keys are
// LoopConfig::from_document's. Unknown keys and impossible values are pace::Errors naming the
// file and the key. Torch-free.
//
// A method is a configuration of the same loop from the same round-0 policy, demonstrations
// and seeds (see loop.h); the methods are registered in loop/methods.h.
#include <cstdint>
#include <string>
#include <vector>

#include "core/config.h"
#include "core/config_fields.h"
#include "credit/credit_labels.h"
#include "critic/critic_config.h"
#include "nn/lr_schedule.h"
#include "nn/visual_features.h"
#include "policy/policy_config.h"
#include "policy/router.h"

namespace pace::loop {

struct RunSettings {
  int rounds = 4;                      // N: rounds after round 0 (paper: 4)
  std::vector<int64_t> seeds = {0, 1, 2};  // training seeds (paper: 3)
  std::vector<std::string> methods = {"sft", "recap", "pace"};
  bool curriculum_ablation = false;    // paper Table 3: PR-CFG and FACD both distilled each round
  int distill_steps = 0;               // optimiser steps of each round's distillation, 0: policy.steps
  int threads = 1;                     // training shards and labelling passes at once (README, issue 14)
  int collect_threads = 2;             // simulation threads (results do not depend on it)

  // Every key once (core/config_fields.h); LoopConfig::from_document checks seeds and methods.
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("rounds", rounds, AtLeast{0});
    v("seeds", seeds);
    v("methods", methods);
    v("curriculum_ablation", curriculum_ablation);
    v("distill_steps", distill_steps, AtLeast{0});
    v("threads", threads, AtLeast{1});
    v("collect_threads", collect_threads, AtLeast{1});
  }
};

struct SimSettings {
  std::vector<int64_t> task_ids;       // empty: all tasks
  int64_t demos_per_task = 10;         // round-0 noisy-expert demonstrations (paper: 10)
  double demo_noise = 0.3;             // ExpertSettings::noise of the demonstrations
  int64_t rollouts_per_task = 10;      // |Delta_R| per task and round
  int64_t valid_demos_per_task = 4;    // noisy-expert episodes of the critic's validation set
  double valid_noise = 0.6;            // noisier, so the validation set holds failures too

  // Every key but `tasks` ("all" or a list of ids, read by LoopConfig::from_document).
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("demos_per_task", demos_per_task, AtLeast{1});
    v("demo_noise", demo_noise, InRange{0.0, 10.0});
    v("rollouts_per_task", rollouts_per_task, AtLeast{1});
    v("valid_demos_per_task", valid_demos_per_task, AtLeast{1});
    v("valid_noise", valid_noise, InRange{0.0, 10.0});
  }
};

// [pretrain]: the stand-in for VLA pretraining (loop/pretrain.h). One corpus and one
// checkpoint per run folder, shared by every seed and method.
struct PretrainSettings {
  bool enabled = true;                 // false: round 0 trains SFT from fresh weights (no pretraining)
  std::vector<int64_t> task_ids;       // empty: all tasks (the corpus is multi-task, like a VLA's)
  int64_t episodes_per_task = 30;      // noisy-expert episodes per task in the corpus
  double noise = 0.5;                  // ExpertSettings::noise: noisier than the demos, for coverage
  int64_t first_state = 2000;          // corpus initial states: first_state .. + episodes_per_task - 1
  int steps = 15000;                   // optimiser steps of the pretrained policy
  // The pretraining's learning-rate schedule, apart from [policy]'s (the fine-tuning's).
  // Measured once each (docs/experiments.md, 2026-12-14): SFT with the cosine from a
  // constant-rate pretrained policy 106 / 108 successes of 150, from a cosine-pretrained one
  // 87 / 94 (4,000 steps: 101), though the cosine one scored better before fine-tuning (68 vs 49).
  nn::LrSchedule lr_schedule = nn::LrSchedule::kConstant;
  uint64_t seed = 7;                   // corpus and training seed (not a training seed of the methods)

  // Every key but `tasks` (as [sim]'s).
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("enabled", enabled);
    v("episodes_per_task", episodes_per_task, AtLeast{1});
    v("noise", noise, InRange{0.0, 10.0});
    v("first_state", first_state, AtLeast{0});
    v("steps", steps, AtLeast{1});
    v("lr_schedule", named(lr_schedule, nn::lr_schedule_name, nn::parse_lr_schedule));
    v("seed", seed, AtLeast{0});
  }
};

// [credit_eval]: `pace credit eval` on each round's critic and Delta_R (eval/credit_eval.h):
// Monte-Carlo values of the incoming policy at sampled frames. Costly (N rollouts per frame),
// so off unless a config asks for it.
// [observations]: which observation keys the critic's and the policy's encoders read. The
// paper: "privileged states supervise offline heads but never enter critic or policy
// observations". The critic reads camera features (obs/features of the frozen visual encoder,
// [features]), proprioception and the instruction; obs/state (object poses, drawer and knob
// joints) only makes the offline phase / progress targets. Deviation (README): the policy
// reads obs/state + proprio, because an image policy does not fit the demo's CPU budget.
struct ObservationSettings {
  std::vector<std::string> critic = {"features", "proprio"};
  std::vector<std::string> policy = {"state", "proprio"};
  int64_t image_size = 64;   // square camera frames rendered for the critic's keys
  bool keep_images = false;  // keep the rendered frames in the run folder's stores (else features only)

  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("critic", critic);
    v("policy", policy);
    v("image_size", image_size, AtLeast{8});
    v("keep_images", keep_images);
  }
};

// [features]: the frozen visual encoder (nn/visual_features.h), trained once per run folder
// on a noisy-expert corpus with camera frames at the pretraining states, shared by every seed
// and method (like the pretrained policy).
struct FeatureSettings {
  nn::VisualFeatureConfig encoder;  // the fields of VisualFeatureConfig, except `threads` ([run])
  int64_t episodes_per_task = 6;    // encoder corpus: episodes per task, states pretrain.first_state..

  // This section's own key; the encoder's come from VisualFeatureConfig's overlay.
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("episodes_per_task", episodes_per_task, AtLeast{1});
  }
};

// Privileged simulator keys: never read by the loop's critic (LoopConfig::validate).
bool is_privileged_obs_key(const std::string& key);

struct CreditEvalSettings {
  bool enabled = false;
  int64_t frames_per_episode = 2;  // K anchor frames per episode (0: two per phase)
  int64_t rollouts = 4;            // N continuations per value frame
  // The methods whose critics are checked; empty: every method with a critic. A long
  // protocol checks the compared methods (ReCAP, PACE) and leaves the ablations out.
  std::vector<std::string> methods;
  bool checks(const std::string& method) const;

  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("enabled", enabled);
    v("frames_per_episode", frames_per_episode, AtLeast{0});
    v("rollouts", rollouts, AtLeast{2});  // its two halves give the reliability
    v("methods", methods);
  }
};

struct EvalSettings {
  int64_t states_per_task = 20;  // fixed ordered evaluation initial states (paper: 20)
  int64_t first_state = 1000;    // evaluation states are first_state .. first_state + n - 1
  uint64_t seed = 12345;         // fixed evaluation seed, the same for every method
  int64_t boundary_radius = 10;  // Boundary MAE: frames within +-radius of a transition
  // Rollout videos of the first training seed's last evaluation (and of round 0, the SFT
  // rows): per method and task one success and one failure, replayed and filmed after the
  // evaluation (sim/rollout_video.h); the report links them. Off: no video work at all.
  bool videos = false;
  int video_size = 96;  // each camera's square picture, even, 16..512
  // false: only round 0 and the last round are evaluated (the paper reports the final SR),
  // except where the curriculum ablation compares both objectives every round. The router
  // never needs an evaluation (it reads Delta_R's success rate).
  bool every_round = true;

  // Every key once; LoopConfig::from_document checks video_size's parity and ceiling.
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("states_per_task", states_per_task, AtLeast{1});
    v("first_state", first_state, AtLeast{0});
    v("seed", seed, AtLeast{0});
    v("boundary_radius", boundary_radius, AtLeast{0});
    v("videos", videos);
    v("every_round", every_round);
    v("video_size", video_size, AtLeast{16});
  }
};

// [study]: `pace study` (loop/study.h), many training seeds of one config evaluated on
// development states that nothing in the loop uses (LoopConfig::validate_study), and exact
// paired tests over the seeds. `pace loop` reads the section and ignores it.
struct StudySettings {
  int64_t states_per_task = 100;  // development initial states per task
  int64_t first_state = 3000;     // development states are first_state .. first_state + n - 1
  int64_t seed = 777;             // episode seeds of the development trials (`pace policy eval --seed`)
  // The paired comparisons "a:b" (the per-seed difference a - b); empty: every method of the
  // study against the first one.
  std::vector<std::string> pairs;

  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("states_per_task", states_per_task, AtLeast{1});
    v("first_state", first_state, AtLeast{0});
    v("seed", seed, AtLeast{0});
    v("pairs", pairs);
  }
};

struct LoopConfig {
  RunSettings run;
  SimSettings sim;
  CriticConfig critic;
  CreditConfig credit;
  PolicyConfig policy;
  RouterConfig router;
  EvalSettings eval;
  PretrainSettings pretrain;
  CreditEvalSettings credit_eval;
  ObservationSettings observations;
  FeatureSettings features;
  StudySettings study;

  // Training initial states are below this index: demos 0.., then each round's rollouts.
  // Validation episodes start at 900, the evaluation states at eval.first_state.
  static constexpr int64_t kValidFirstState = 900;

  // Reads every section; unknown sections or keys and impossible values are pace::Errors.
  static LoopConfig from_document(ConfigDocument& doc);
  static LoopConfig from_file(const std::string& path);
  static LoopConfig from_string(const std::string& text, const std::string& name = "<string>");
  void validate() const;  // cross-section checks (state ranges disjoint, known methods)
  // The development states of [study] miss every state the loop uses (training, validation,
  // evaluation, pretraining corpora): a pace::Error naming study.first_state otherwise.
  void validate_study() const;

  // The critic reads obs/features (so the loop trains the visual encoder and adds features).
  bool critic_reads_features() const;
  // Cameras rendered in the loop's collections: those the critic's or the policy's keys need.
  bool render_agentview() const;
  bool render_eye_in_hand() const;
  bool policy_reads(const std::string& key) const;

  // Initial state of round R's first rollout of a task (R >= 1).
  int64_t rollout_first_state(int round) const;
};

// pace::Error naming `key` when a method is not in the registry (loop/methods.h).
void check_method(const std::string& method, const std::string& key);
// Parses "0-14", "0,3,7" or "0-4,9": ascending, each seed once; an empty range ("5-3"), a
// negative or malformed seed is a pace::Error naming `key`.
std::vector<int64_t> parse_seed_list(const std::string& text, const std::string& key = "--seeds");
// Parses "sft,recap,pace".
std::vector<std::string> parse_method_list(const std::string& text);

// FNV-1a of the config text, as 16 hex digits: the identity of a run folder's config.
std::string config_hash(const std::string& text);

}  // namespace pace::loop

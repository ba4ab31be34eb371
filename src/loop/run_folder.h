#pragma once
// The layout of a `pace loop` run folder (see loop.h): the loop writes it, `pace report`
// reads it, and both spell it through these functions only. Torch-free.
#include <cstdint>
#include <string>
#include <vector>

namespace pace::loop {

// Files of a round folder.
inline constexpr const char* kEvalFile = "eval.json";             // eval::EvalResult
inline constexpr const char* kCriticMetricsFile = "critic_metrics.json";
inline constexpr const char* kCurvesFile = "curves.json";         // Figure 1 episodes
inline constexpr const char* kRouterFile = "router.json";         // RouterDecision
inline constexpr const char* kPolicyFile = "policy.pt";
inline constexpr const char* kCreditEvalFile = "credit_eval.json";    // eval::CreditEvalResult
inline constexpr const char* kEvalRolloutsFile = "eval_rollouts.h5";  // the evaluation's episodes, when kept

std::string seed_dir_name(int64_t seed);
// RUN/shared/pretrain: the pretrained base policy shared by every seed and method
// (loop/pretrain.h), with its corpus and summary.
std::string pretrain_dir(const std::string& run_dir);
std::string pretrain_corpus_path(const std::string& run_dir);   // corpus.h5
std::string pretrain_policy_path(const std::string& run_dir);   // policy.pt
std::string pretrain_summary_path(const std::string& run_dir);  // pretrain.json
// The frozen visual encoder of the critic's obs/features ([features]), in the same folder.
std::string encoder_corpus_path(const std::string& run_dir);   // encoder_corpus.h5
std::string encoder_path(const std::string& run_dir);          // visual_encoder.pt
std::string encoder_summary_path(const std::string& run_dir);  // visual_encoder.json
// RUN/shared/seed_<s>/round_0: demos, validation set, SFT policy and its evaluation.
std::string shared_round0_dir(const std::string& run_dir, int64_t seed);
// RUN/shared/seed_<s>/round_0/delta_1.h5: round 1's rollouts. Every method collects them
// with the same round-0 policy, initial states and seed, so they are collected once per seed
// and copied into each method's round 1.
std::string shared_delta1_path(const std::string& run_dir, int64_t seed);
// RUN/<method>/seed_<s>/round_<R>; round 0 is the shared one.
std::string method_round_dir(const std::string& run_dir, const std::string& method, int64_t seed, int round);
// ROUND/curriculum_<objective>: the curriculum ablation's policy of one objective.
std::string curriculum_dir(const std::string& round_dir, const std::string& objective);
// ROUND/<file>.
std::string round_file(const std::string& round_dir, const std::string& file);
// ROUND/videos: rollout videos of the round's evaluation ([eval] videos), and its index
// ROUND/videos/videos.json (written last: the videos are complete when it exists).
std::string videos_dir(const std::string& round_dir);
std::string videos_index_path(const std::string& round_dir);

// A fresh run folder gets the config text and its hash (DIR/config.toml, DIR/config.hash,
// the hash written last); with `resume` a folder made from the same config is continued.
// Bad input is one pace::Error before anything is written: a folder that holds a run without
// `resume`, one made from another config (by the stored hash), a non-empty folder of
// something else (`verb` names the command whose folder it is not). Returns whether the
// folder held a run already.
bool prepare_run_folder(const std::string& dir, const std::string& text, const std::string& hash, bool resume,
                        const std::string& verb);

// Readers of a finished run: seeds with a shared round-0 folder, ascending.
std::vector<int64_t> shared_seeds(const std::string& run_dir);
// Seeds of a method's folder, ascending.
std::vector<int64_t> method_seeds(const std::string& run_dir, const std::string& method);
// Rounds R >= 1 of (method, seed) whose folder holds `file`, ascending.
std::vector<int> method_rounds_with(const std::string& run_dir, const std::string& method, int64_t seed,
                                    const std::string& file);

}  // namespace pace::loop

#pragma once
// `pace credit eval`: the critic's step-level credit checked against Monte-Carlo ground truth.
// The embedded benchmark can restore any recorded frame exactly (sim::Env::restore), so the
// value of a state under a policy is estimated by rolling the policy out N times from it:
//
//   V(t) = mean over n of  sum_{k<m_n} gamma^k + gamma^{m_n} c_term,n          (eq (2) from t)
//
// with m_n the steps continuation n took to success or the step limit (which counts from the
// episode start, so m_n <= L - t) and c_term,n = 0 on success, C_fail on failure (eq (1));
// gamma and C_fail are the critic's. At K sampled frames of every episode this reports, per
// task and overall (pooled over frames): the MAE of C_hat and C_raw against V and against the
// single realised return y_t (eq (2) of the recorded episode), the MAE of y_t against V (the
// outcome noise a critic trained on y cannot remove), the Spearman correlation between the
// critic's eq (10) credit and the same credit computed from V, and the precision of the
// positive and negative labels against V-based labels. V-based labels follow credit/'s quantile
// rule without protection; where a task's V credits are all equal (a policy that fails from
// every frame: V = remaining steps + C_fail, so eq (10) is 0 everywhere) every frame is
// V-positive and rho is undefined: V says nothing about credit there.
//
//   CreditEvalResult r = evaluate_credit_files({"critic.pt", "policy.pt", "rollouts.h5", ""}, options,
//                                              /*progress_bar=*/true);
//   std::cout << r.to_text();
//
// Torch-free header; the critic and the policy come in through their torch-free front ends,
// or, for tests and other value sources, as a FrameCostFn and any sim::ActionSourceFactory.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "credit/credit_labels.h"
#include "data/episode.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "sim/collect.h"
#include "sim/env.h"
#include "targets/target_labels.h"

namespace pace::eval {

// Where the anchor frames of an episode lie.
enum class AnchorChoice {
  kPhase,       // every phase boundary, then evenly spaced frames (credit_eval_frames)
  kStratified,  // K equal strata of the episode, one frame drawn uniformly in each (seeded)
};
std::string anchor_choice_name(AnchorChoice choice);      // "phase", "stratified"
AnchorChoice parse_anchor_choice(const std::string& name);  // pace::Error naming --anchors

struct CreditEvalOptions {
  int64_t frames_per_episode = 0;  // K anchor frames per episode; 0: two per phase of the task
  AnchorChoice anchors = AnchorChoice::kPhase;
  // N continuations per value frame, >= 2: its two halves (even and odd n) give the split-half
  // reliability of the Monte-Carlo credit.
  int64_t rollouts = 8;
  int64_t bootstrap = 1000;  // resamples of episodes for the correlations' 95% intervals, >= 0 (0: none)
  // Common random numbers: continuation n of every value frame of an episode gets the same seed
  // and the policy draws its noise per row by absolute episode step (eval::RolloutNoise::kPerRow),
  // so the continuations from t and t + H share their noise from frame t + H on.
  bool shared_noise = false;
  // Also rank every credit source the critic and the store offer against the same
  // Monte-Carlo credit (CreditEvalResult::leaderboard).
  bool leaderboard = false;
  uint64_t seed = 0;               // continuation seeds derive from (seed, task, episode, frame, n)
  size_t num_envs = 8;             // environments per task; fixed, so results do not depend on threads
  size_t num_threads = 0;          // simulation threads, 0: all cores
  CreditConfig credit;             // H of eq (10); q_pos, q_neg (and protection) for the labels
};

// Per-frame costs of one recorded episode in return units, [T] each: what the critic predicts.
struct FrameCosts {
  std::vector<double> cost_hat;
  std::vector<double> cost_raw;
  // The cost eq (10) runs on when it is not C_hat ([credit] source = "phase_progress": the
  // critic's phase-progress cost, credit/phase_progress_credit.h); empty: C_hat.
  std::vector<double> credit_cost;
  // For the leaderboard, where known: the critic's phase-progress cost (both heads) and the
  // simulator's privileged one (credit/phase_progress_credit.h); empty: not offered.
  std::vector<double> cost_phase_progress;
  std::vector<double> cost_privileged;
};
using FrameCostFn = std::function<FrameCosts(const Episode&)>;

// One anchor frame.
struct CreditEvalFrame {
  std::string episode;  // demo name
  int64_t task_id = -1;
  int64_t frame = 0;
  int64_t length = 0;  // T of the recorded episode
  bool success = false;
  int16_t phase = -1;             // recorded phase at the frame
  double value_mc = 0.0;          // V(t)
  double value_mc_std = 0.0;      // standard deviation of the N continuation returns
  double value_mc_success = 0.0;  // fraction of continuations that succeeded
  double realised = 0.0;          // y_t, eq (2) of the recorded episode
  double cost_hat = 0.0;
  double cost_raw = 0.0;
  double credit_critic = 0.0;  // eq (10) from C_hat (or the credit source's cost, FrameCosts::credit_cost)
  double credit_mc = 0.0;      // eq (10) from V
  double bootstrap_mc = 0.0;   // the B of that eq (10): V(t + k), or the terminal cost when t + k = T
  double credit_mc_a = 0.0;    // eq (10) from the even-numbered continuations' V alone
  double credit_mc_b = 0.0;    // ... from the odd-numbered ones: the split halves
  bool interior = false;       // t + H < T: the window ends inside the episode
  int16_t label = 0;           // Condition of the evaluated labels
  int16_t label_mc = 0;        // Condition from the V credit (task-wise quantiles, no protection)
};

// Figures over a set of anchor frames (one task, or all).
struct CreditEvalGroup {
  int64_t task_id = -1;  // -1: all tasks
  std::string task_name;
  int64_t episodes = 0;
  int64_t frames = 0;
  double mae_hat_mc = 0.0;          // mean |C_hat - V|
  double mae_raw_mc = 0.0;          // mean |C_raw - V|
  double mae_hat_realised = 0.0;    // mean |C_hat - y|
  double mae_raw_realised = 0.0;    // mean |C_raw - y|
  double mae_realised_mc = 0.0;     // mean |y - V|: outcome noise
  double credit_spearman = 0.0;     // Spearman(credit_critic, credit_mc), NaN when undefined
  double credit_spearman_lo = 0.0;  // its 95% percentile interval over resampled episodes (NaN: none)
  double credit_spearman_hi = 0.0;
  // Split-half reliability of the Monte-Carlo credit: Spearman(credit_mc_a, credit_mc_b) r,
  // Spearman-Brown corrected to the full N, 2r / (1 + r). A correlation with MC credit cannot
  // exceed about sqrt(reliability): read rho beside it.
  double mc_reliability = 0.0;
  // Within episodes: each episode's credits (critic's and MC's) minus their episode mean, so
  // that what differs between episodes (their outcome) does not count; the step-level question.
  double within_spearman = 0.0, within_spearman_lo = 0.0, within_spearman_hi = 0.0;
  double within_mc_reliability = 0.0;
  // The same over interior anchors (t + H < T) alone: the frames whose credit does not touch
  // the episode's end.
  int64_t interior_frames = 0;
  double interior_spearman = 0.0;
  double interior_spearman_lo = 0.0;
  double interior_spearman_hi = 0.0;
  double interior_mc_reliability = 0.0;
  // Anchors of failed episodes whose window reaches the end (the last H frames), and how many
  // the evaluated labels call positive.
  int64_t failed_tail_frames = 0;
  int64_t failed_tail_positives = 0;
  int64_t positives = 0;            // frames labelled positive
  int64_t positives_agree = 0;      // ... that V labels positive too
  double positive_precision = 0.0;  // positives_agree / positives, NaN when no positive
  int64_t negatives = 0;
  int64_t negatives_agree = 0;
  double negative_precision = 0.0;
};

// One credit source against the Monte-Carlo credit: eq (10) on some per-frame cost (or a
// baseline), labelled by credit/'s rule over every frame of the store.
struct CreditLeaderboardRow {
  std::string source;       // e.g. "C_hat (terminal)", "privileged progress", "random"
  std::string description;  // what its credit is
  int64_t frames = 0;
  double spearman = 0.0, spearman_lo = 0.0, spearman_hi = 0.0;  // with MC credit, 95% interval
  int64_t interior_frames = 0;
  double interior_spearman = 0.0, interior_spearman_lo = 0.0, interior_spearman_hi = 0.0;
  double within_spearman = 0.0, within_spearman_lo = 0.0, within_spearman_hi = 0.0;  // within episodes
  // Precision of its top q_pos (task-wise, no protection) against the MC credit's top q_pos.
  double top_precision = 0.0;
  // Its labels (credit/'s rule with protection, every frame of the store): positives in
  // failures' last H frames, of those frames.
  int64_t failed_tail_frames = 0;
  int64_t failed_tail_positives = 0;
};

struct CreditEvalResult {
  std::vector<CreditEvalGroup> tasks;  // ascending task id
  CreditEvalGroup overall;
  std::vector<CreditEvalFrame> frames;  // by episode in store order, then frame
  std::vector<CreditLeaderboardRow> leaderboard;  // with CreditEvalOptions::leaderboard
  int64_t value_frames = 0;             // frames whose V was estimated (anchors and their t + H)
  int64_t continuations = 0;            // value_frames * rollouts
  int64_t control_steps = 0;            // simulated after the restored frames, over all continuations
  int64_t replayed_steps = 0;           // replayed to restore frames (once per distinct frame and task run)
  CreditEvalOptions options;
  double gamma = 1.0;         // the critic's discount, used by eq (2) and (10)
  std::string labels_source;  // the labels file, or "recomputed"

  // {"options": {...}, "overall": {group}, "tasks": [{group}], "frames": [{frame}],
  //  "value_frames", "continuations", "control_steps", "replayed_steps", "labels_source"};
  // NaN figures are null.
  std::string to_json() const;
  // One line per task and an overall line.
  std::string to_text() const;
  // The leaderboard as a markdown table (empty without one).
  std::string leaderboard_markdown() const;
};

// The anchor frames of an episode of length T with per-frame phases: every phase boundary
// (the first frame of a new phase), then evenly spaced frames, K in all (K >= T: every frame),
// ascending. K evenly chosen boundaries when there are more than K.
std::vector<int64_t> credit_eval_frames(const std::vector<int16_t>& phase, int64_t k);
// K stratified anchors of an episode of length T: frame floor(i T / K) + a uniform draw in its
// stratum, i < K, from `rng` (K >= T: every frame), ascending.
std::vector<int64_t> stratified_frames(int64_t length, int64_t k, uint64_t seed);

// Spearman-Brown split-half reliability from two halves' values: r = Spearman(a, b), 2r / (1 + r);
// NaN when r is undefined or r <= -1.
double split_half_reliability(const std::vector<double>& a, const std::vector<double>& b);

// Everything the evaluation needs about where values come from.
struct CreditEvalSources {
  FrameCostFn costs;                               // the critic (or any per-frame cost)
  const RemainingCostModel* cost_model = nullptr;  // gamma and C_fail per task (the critic's)
  sim::ActionSourceFactory policy;                 // the continuations' actions
  sim::EnvOptions env;                             // what the continuation envs observe (state is always on)
  const LabelsFile* labels = nullptr;              // null: conditions recomputed from the critic's credit
  std::string labels_source = "recomputed";
  ReadOptions read;  // which parts of the store the cost function needs
};

// Reads `data` episode by episode, checks that every episode can be restored (a benchmark
// task, an init state, the task's step limit) before any rollout, and evaluates. Bad input is
// one pace::Error naming the file and the demo.
// With progress_bar, a bar over the continuations on stderr.
CreditEvalResult evaluate_credit(const EpisodeReader& data, const CreditEvalSources& sources,
                                 const CreditEvalOptions& options, bool progress_bar = false);

struct CreditEvalPaths {
  std::string critic;  // checkpoint from `pace critic train`
  std::string policy;  // checkpoint from `pace policy train`; rolled out with its own guidance
  std::string data;    // the episodes to evaluate (collected in the benchmark)
  std::string labels;  // optional labels file (`pace credit label`); empty: recomputed
  // Optional cross-fit (credit/cross_fitting.h, `pace critic train --cross-fit`): each episode's
  // costs from the fold critic that held it out; `critic` is then the reference for the cost
  // model, which the fold critics must share.
  std::string cross_fit;
};

// The critic, the policy and the files: checks everything (compatibility of the critic with
// the data, of the policy with the benchmark's observations, labels matching the data, the
// options) before any rollout, then evaluate_credit. With labels, their horizon, q_pos,
// q_neg and credit source (file attributes) replace options.credit's, so V credit is computed
// like theirs. With the phase_progress source (and a critic with both heads) the critic's
// credit is eq (10) on its phase-progress cost, L_task taken from the evaluated store's
// successes (the loop labels demos + rollouts, so its L_task can differ slightly).
CreditEvalResult evaluate_credit_files(const CreditEvalPaths& paths, const CreditEvalOptions& options,
                                       bool progress_bar = false);

// pace::Error naming the option when an option is out of range.
void validate_credit_eval_options(const CreditEvalOptions& options);

}  // namespace pace::eval

#pragma once
// Step-level credit (paper eq (10)) and its conditions: task-wise quantile thresholds,
// the positive set of eq (13), and positive-sample protection. Torch-free: it works on the
// critic's corrected costs in return units, so any critic (or a user's own values) can feed it.
//
// Shift property (paper, after eq (10)). Let C_hat' = C_hat + kappa on every frame of a task,
// with the terminal cost unchanged (it is a fact of the outcome, not a critic output). Then
//   - a frame whose window stays inside the episode (t + H < T) gets s' = s + (1 - gamma^H) kappa,
//     a task-wise constant; with gamma = 1 it is unchanged;
//   - a frame whose window reaches the end (t + H >= T, the last min(H, T) frames) gets
//     s' = s + kappa, because its bootstrap term is the unshifted terminal cost.
// If the terminal cost is shifted by the same kappa as well (a shift of the whole cost scale),
// every frame gets s' = s + (1 - gamma^k) kappa with k = min(H, T - t): a constant, in fact 0,
// when gamma = 1, and so the conditions are exactly unchanged. Task-wise quantile thresholds
// move with any task-wise constant added to all of a task's credits, so such a constant never
// changes the conditions (tests/credit/test_credit_labels.cpp checks each statement).
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/config_fields.h"
#include "data/episode.h"

namespace pace {

enum class Condition : int16_t { kNone = 0, kPositive = 1, kNegative = 2 };

// What the cost in eq (10) is (credit/phase_progress_credit.h).
enum class CreditSource {
  kCost,           // the critic's corrected remaining cost C_hat: the paper's eq (10)
  kPhaseProgress,  // the remaining cost implied by the critic's own phase and progress heads (our deviation)
};
std::string credit_source_name(CreditSource source);           // "cost", "phase_progress"
CreditSource parse_credit_source(const std::string& name);     // pace::Error listing the valid names

// Where eq (10)'s window ends on a failed episode whose last frames are within H of its end.
// A failure here is a time-out: the step limit cut the episode, it did not end the task. The
// paper bootstraps such a window from the terminal cost C_fail, so the credit of the last H
// frames is the critic's residual against the realised end; a critic that does not see time
// predicts the mean failure cost for a stalled state whose time-limited remaining cost is
// lower, and those stalls come out positive. The alternatives (our deviation, measured in
// docs/experiments.md):
enum class FailureEnd {
  kTerminal,   // the paper: B = c_term = C_fail at frame T
  kTruncated,  // a time-out is truncated, not terminal (time-limit bootstrapping, Pardo et al. 2018):
               // past the last frame the state is taken to stay put, B = C_hat_{T-1} after the full H steps
  kExcluded,   // the last H frames of a failure get no condition and stay out of the thresholds
};
std::string failure_end_name(FailureEnd end);                  // "terminal", "truncated", "excluded"
FailureEnd parse_failure_end(const std::string& name);         // pace::Error listing the valid names

struct CreditConfig {
  int horizon = 10;          // H in eq (10); RLinf's RECAP lookahead is also 10
  double q_pos = 0.3;        // top fraction of a task's frames that is positive, in (0, 1)
  double q_neg = 0.3;        // bottom fraction that is negative, in (0, 1)
  double rho_fail = 0.3;     // cap: failed-episode positives <= rho_fail * task positives, in [0, 1]
  bool demos_positive = true;  // expert demonstrations always positive (protection)
  // kPhaseProgress applies to critics with both heads (full, no_temporal, no_motion); a critic
  // without them (raw: the ReCAP critic, no_phase, no_progress) is labelled from C_hat, and the
  // labels file says which source each labelling used.
  CreditSource source = CreditSource::kCost;
  FailureEnd failure_end = FailureEnd::kTerminal;
  // Cross-fitting (credit/cross_fitting.h; our addition): 0 labels with the critic that trained
  // on the labelled episodes, as the paper does; k >= 2 splits them into k folds, each labelled
  // by a critic trained without it. The loop trains the k critics beside its own.
  int cross_fit = 0;

  // Every field once (core/config_fields.h), with the range a config file must respect.
  template <class V>
  void fields(V& v) {
    using namespace config_fields;
    v("horizon", horizon, AtLeast{1});
    v("q_pos", q_pos, InRange{0.0, 1.0, true, true});  // quantiles live in (0, 1)
    v("q_neg", q_neg, InRange{0.0, 1.0, true, true});
    v("rho_fail", rho_fail, InRange{0.0, 1.0});
    v("demos_positive", demos_positive);
    v("source", named(source, credit_source_name, parse_credit_source));
    v("failure_end", named(failure_end, failure_end_name, parse_failure_end));
    v("cross_fit", cross_fit, AtLeast{0});  // 1 is refused by validate_credit_config
  }
  // Reads [credit] (`pace loop`, `pace credit label --config`); unknown keys and values out of
  // range are pace::Errors naming the file and the key.
  void overlay(ConfigSection& section);
};

// Throws pace::Error naming the offending key when a value is outside its range.
void validate_credit_config(const CreditConfig& config);

// eq (10): s_t = C_hat_t - [sum_{i<H} gamma^i c_{t+i} + gamma^H C_hat_{t+H}], c = 1 per step.
// Past the episode's end the terminal cost (0 on success, c_fail on failure) stands in for
// C_hat: a window that reaches frame T uses sum_{i<T-t} gamma^i + gamma^(T-t) c_term.
// This matches the target of eq (2), y_T = c_term, so s_t = 0 for every frame when C_hat = y.
std::vector<double> credit_scores(const std::vector<double>& cost_hat, bool success, double c_fail,
                                  double gamma, int horizon);
// The same with the terminal cost given directly (credit_scores uses eq (1) to get it).
std::vector<double> credit_scores_from_terminal(const std::vector<double>& cost_hat, double terminal_cost,
                                                double gamma, int horizon);

// The window of eq (10) at frame t of an episode of `length` frames: k = min(H, T - t) steps of
// survival cost, then the bootstrap: C_{t+k} while t + k < T, the terminal cost when the window
// reaches the end. credit_scores and any other per-frame value column (the Monte-Carlo values
// of `pace credit eval`) go through these two functions, so eq (10) is written once.
struct CreditWindow {
  int64_t steps = 0;         // k
  bool reaches_end = false;  // t + k == T: B is the terminal cost
};
CreditWindow credit_window(int64_t t, int64_t length, int horizon);
// eq (10) at one frame: s_t = C_t - [sum_{i<k} gamma^i + gamma^k B].
double credit_score(double cost_t, double bootstrap, int64_t steps, double gamma);

// eq (10) over an episode under `config.failure_end`: the paper's credit_scores for successes
// and for FailureEnd::kTerminal / kExcluded (whose frames are dropped by assign_conditions);
// for kTruncated a failure's windows that pass the last frame bootstrap from its C_hat after
// the full H steps. The one entry point for labelling (the critic's cost or any other cost).
std::vector<double> episode_credit(const std::vector<double>& cost, bool success, double c_fail, double gamma,
                                   const CreditConfig& config);
// Frames of a failed episode that FailureEnd::kExcluded leaves without a condition: the last
// min(H, T) (those whose window reaches the end); 0 for successes and other rules.
int64_t excluded_tail_frames(const EpisodeInfo& info, int64_t length, const CreditConfig& config);

// The q-quantile of values by linear interpolation between order statistics, numpy's default
// ("linear", R's type 7): sort x, h = (n - 1) q, Q = x[floor h] + (h - floor h)(x[floor h + 1] - x[floor h]).
// Throws pace::Error on an empty input or q outside [0, 1].
double linear_quantile(std::vector<double> values, double q);

struct EpisodeCredit {
  std::string name;  // demo name
  EpisodeInfo info;  // task_id, success, source used by thresholds and protection
  std::vector<double> credit;  // s_t, [T]
};

struct TaskThresholds {
  double tau_pos = 0.0;  // linear_quantile(all task credits, 1 - q_pos); s >= tau_pos is a positive candidate
  double tau_neg = 0.0;  // linear_quantile(all task credits, q_neg); s <= tau_neg (and not positive) is negative
  int64_t frames = 0;
  int64_t positives = 0;  // final positives, eq (13) after protection
  int64_t negatives = 0;
  int64_t failed_positive_candidates = 0;  // failed-episode frames with s >= tau_pos
  int64_t failed_positives_kept = 0;       // after the rho_fail cap
  int64_t demo_frames = 0;                 // frames of expert demonstrations (source demo)
  int64_t demo_frames_forced_positive = 0;  // demo frames with s < tau_pos made positive by protection
  // The last min(H, T) frames of failed episodes (the windows that reach a time-out), and how
  // many of them are positive: a stall taught as good shows here.
  int64_t failed_tail_frames = 0;
  int64_t failed_tail_positives = 0;
};

struct CreditLabels {
  CreditConfig config;                                     // the configuration that produced the labels
  std::map<std::string, std::vector<int16_t>> condition;  // by demo name, values of Condition
  std::map<int64_t, TaskThresholds> thresholds;            // by task_id
  // {"config": {...}, "tasks": {"<task_id>": {"tau_pos": .., "tau_neg": .., counts ..}}};
  // stored as an attribute of the labels file.
  std::string thresholds_json() const;
};

// Conditions for every frame of every episode, per task:
//   1. tau_pos, tau_neg from all of the task's frames (demonstrations and failures included);
//   2. with demos_positive, every frame of a demonstration (source demo) is positive;
//   3. frames of other successful episodes: positive if s >= tau_pos, else negative if
//      s <= tau_neg, else none;
//   4. failed episodes (success false; demonstrations too when demos_positive is off):
//      candidates s >= tau_pos enter the positive set in descending credit order (ties: input
//      order of episodes, then frame index) while the kept count F satisfies
//      F <= rho_fail * (P + F), P = positives of non-failed episodes (demonstrations included);
//      the remaining candidates are none; non-candidates are negative if s <= tau_neg, else none.
//      So a task with neither a successful episode nor a demonstration has no positives unless
//      rho_fail = 1 (the paper's supplementary fallback rules are not available to us).
// Bad input (a duplicate demo name, a non-finite credit, credit length differing from
// num_samples when that is set, a bad config) is a pace::Error naming the demo.
CreditLabels assign_conditions(const std::vector<EpisodeCredit>& episodes, const CreditConfig& config);

}  // namespace pace

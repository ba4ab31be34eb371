#pragma once
// Rollout evaluation in the embedded benchmark, as the paper reports it: per task the
// success rate (SR) over a fixed ordered set of evaluation initial states and AvgT, the mean
// length of the successful episodes; overall SR = mean of the task SRs, overall AvgT over
// all successful episodes. Per-trial outcomes are kept in init-state order, so two policies
// evaluated with the same options are paired trial by trial (Wilcoxon, Fisher in statistics.h).
//
//   RolloutEvalOptions options;  options.task_ids = {0, 3};  options.trials_per_task = 20;
//   EvalResult r = evaluate_rollouts(options, make_policy_action_source_factory(policy, rule));
//   std::cout << r.to_text();
#include <cstdint>
#include <string>
#include <vector>

#include "sim/collect.h"
#include "sim/env.h"

namespace pace {
class ProgressBar;
}

namespace pace::eval {

// Environments per task when RolloutEvalOptions::num_envs is 0: sim::policy_batch_envs.
inline constexpr size_t kDefaultEvalEnvs = sim::kPolicyBatchEnvs;

struct RolloutEvalOptions {
  std::vector<int64_t> task_ids;
  int64_t trials_per_task = 50;
  int64_t first_init_state = 1000;  // trial i starts from init state first + i; disjoint from training's 0..999
  uint64_t seed = 0;                // episode seeds as in sim::episode_seed(seed, task, trial)
  size_t num_envs = 0;              // environments per task, 0: min(trials, kDefaultEvalEnvs)
  size_t num_threads = 0;           // simulation threads, 0: all cores; results do not depend on it
  sim::EnvOptions env;              // what the environments observe (a policy's layout must fit)
  int64_t round = 0;                // stored with recorded episodes
};

struct TaskEvalResult {
  int64_t task_id = -1;
  std::string task_name;
  int64_t trials = 0;
  int64_t successes = 0;
  double success_rate = 0.0;      // successes / trials
  double avg_t_steps = 0.0;       // mean length of successful episodes, NaN when none succeeded
  std::vector<int64_t> init_states;  // per trial, ascending
  std::vector<uint8_t> success;      // per trial, 0/1
  std::vector<int64_t> lengths;      // per trial, control steps
};

struct EvalResult {
  std::vector<TaskEvalResult> tasks;  // in RolloutEvalOptions::task_ids order
  int64_t trials = 0;
  int64_t successes = 0;
  int64_t control_steps = 0;          // over all trials
  double success_rate = 0.0;          // mean of the task success rates
  double avg_t_steps = 0.0;           // over all successful episodes, NaN when none
  uint64_t seed = 0;
  int64_t first_init_state = 0;

  // What was evaluated, filled in by the caller (the loop's eval.json, `pace policy eval`);
  // written to JSON only when set.
  std::string method;          // loop method
  int64_t training_seed = -1;  // loop training seed, -1: not from the loop
  int64_t round = -1;          // loop round, -1: not from the loop
  std::string objective;       // of the evaluated policy
  std::string guidance;        // the guidance kind it was sampled with

  // {"success_rate", "avg_t_steps" (null when NaN), "trials", "successes", "control_steps",
  //  "seed", "first_init_state", "tasks": [{"task_id", "task_name", "trials", "successes",
  //  "success_rate", "avg_t_steps", "init_states", "success", "lengths"}]}, and "method",
  //  "training_seed", "round", "objective", "guidance" when set.
  std::string to_json() const;
  // pace::Error on a missing or bad field, naming `file`.
  static EvalResult from_json(const std::string& json, const std::string& file = "");
  static EvalResult load(const std::string& path);
  // One line per task and an overall line.
  std::string to_text() const;
};

// Runs trials_per_task episodes of every task with the factory's action source and scores
// them. With a non-empty record_path the episodes are also written to a new store there
// (atomically, after the last episode). With a filmer every episode is offered to it in
// trial order (sim/rollout_video.h; the caller writes the videos). Bad options are one
// pace::Error.
EvalResult evaluate_rollouts(const RolloutEvalOptions& options, const sim::ActionSourceFactory& factory,
                             ProgressBar* progress = nullptr, const std::string& record_path = "",
                             sim::RolloutFilmer* filmer = nullptr);

// Scores finished episodes by their attributes (those of one evaluation, any order, e.g. a
// store's index): per task in `task_ids` order, trials sorted by init state. An episode of a
// task not listed, or a listed task without episodes, is a pace::Error.
EvalResult score_episodes(const std::vector<int64_t>& task_ids, const std::vector<EpisodeInfo>& episodes);

}  // namespace pace::eval

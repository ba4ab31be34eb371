#pragma once
// The iterative loop (paper, "Iterative loop"), methods as configurations of it, and its run
// folder. Torch-free header.
//
// Pretraining (once per run folder, loop/pretrain.h): a multi-task policy on a generated
// corpus, the stand-in for the paper's pretrained VLA. Round 0 (shared by every method of a
// training seed): noisy-expert demonstrations per task and the SFT policy fine-tuned on them
// from the pretrained checkpoint. Round R = 1..N of a method: the current policy collects Delta_R on
// training initial states, the critic trains on D_R = demos + Delta_1..Delta_R, the training
// set (demos + Delta_R) is labelled with credit, the router picks PR-CFG or FACD from the
// incoming rollout success rate (pace), the policy is distilled from the incoming checkpoint,
// and the new policy is evaluated on the fixed evaluation states.
//
// Run folder:
//   RUN/config.toml, RUN/config.hash      the config the folder belongs to (resume checks it)
//   RUN/pace.log                          the log
//   RUN/shared/pretrain/                  corpus.h5, policy.pt, pretrain.json: the pretrained
//                                         base policy, shared by every seed and method
//   RUN/shared/seed_<s>/round_0/          demos.h5, valid.h5, policy.pt, eval.json,
//                                         eval_rollouts.h5 (round-0 evaluation episodes)
//   RUN/<method>/seed_<s>/round_<R>/      rollouts.h5 (Delta_R), critic.pt, critic_metrics.json,
//                                         curves.json, train.h5, labels.h5, router.json,
//                                         policy.pt, eval.json
//   RUN/<method>/seed_<s>/round_<R>/curriculum_<prcfg|facd>/  policy.pt, eval.json (ablation)
// The methods are registered in loop/methods.h; the paths are spelled in loop/run_folder.h.
// The sft method is the round-0 policy (the paper's SFT rows). Each step is complete when
// its artefact exists under its real name (all writes are atomic), so --resume skips it.
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "eval/rollout_evaluation.h"
#include "loop/loop_config.h"
#include "loop/run_folder.h"  // the run folder's paths

namespace pace::dist {
class ProcessGroup;
}

namespace pace::loop {

struct LoopOptions {
  std::string config_path;
  std::string out_dir;
  std::vector<std::string> methods;  // empty: the config's run.methods
  bool resume = false;
  bool progress = true;
  // Started as N processes (pace launch, torchrun-style variables): every rank calls run_loop
  // with the same options and its group. Collections and evaluations are sharded over the
  // ranks, training is data-parallel, rank 0 alone writes the run folder and the others read
  // what it wrote; --resume decides on rank 0 what is done. Null: one process.
  std::shared_ptr<dist::ProcessGroup> group;
  // The training seeds, in place of the config's run.seeds (`pace study` runs one seed per
  // folder); an empty list runs the shared steps alone (pretraining, the visual encoder).
  std::optional<std::vector<int64_t>> seeds;
  // A run folder whose shared pretrained policy and visual encoder this folder links (hard
  // links, else copies) instead of training its own: they depend on the config, not on a
  // training seed. "": none.
  std::string shared_from;
  bool videos = true;  // false: no rollout videos whatever [eval] videos says (the same numbers)
};

// Runs (or resumes) the loop. Bad input: one pace::Error before anything is written.
// A fresh run refuses a folder that already holds a run; --resume refuses a folder made from
// another config (by the stored config text's hash). Across ranks, ranks started with other
// options than rank 0's are refused, and an error of rank 0's writing is every rank's.
void run_loop(const LoopOptions& options);

// The options of an evaluation as the loop evaluates its policies: the config's tasks and
// simulation threads, and the observations the policy reads; `per_task` initial states per
// task from `first_state`, episode seeds from `seed`.
eval::RolloutEvalOptions loop_evaluation_options(const LoopConfig& config, int64_t first_state, int64_t per_task,
                                                 uint64_t seed);
// A stored policy evaluated with those options and the guidance of its objective, in this
// process; `label` names the progress bar (drawn when `progress`).
eval::EvalResult evaluate_policy_file(const std::string& policy_path, const eval::RolloutEvalOptions& options,
                                      const std::string& label, bool progress);

}  // namespace pace::loop

#pragma once
// The methods of the loop, as a registry of specs: a method is a configuration of the same
// loop (paper, "Baselines"), not a fork of it. Each spec says which critic a round trains,
// how it picks the objective, which episodes it distils on, and how the report shows it.
// Adding a method is one entry in method_specs() (methods.cpp), as adding a task is one line
// in sim/tasks/tasks.cpp. Torch-free.
#include <optional>
#include <string>
#include <vector>

#include "critic/critic_config.h"
#include "policy/policy_config.h"

namespace pace::loop {

// The episodes a round's distillation trains on.
enum class TrainingSet {
  kLatestRound,        // demos (protected positives) + Delta_R: the paper's rule
  kSuccessfulSoFar,    // demos + every successful rollout of rounds 1..R: filtered BC
  kSuccessfulLatest,   // demos + the successful rollouts of Delta_R: filtered BC on PACE's data
};

// Where a critic method's per-frame credit comes from. Only kCritic is the method; the others
// bound what credit can buy through the same distillation (docs/results.md).
enum class CreditOrigin {
  kCritic,      // eq (10) on the round's critic (the paper)
  kCriticHeads, // eq (10) on the round's critic's own phase and progress heads ([credit] source = "phase_progress")
  kPrivileged,  // eq (10) on the simulator's privileged phase and progress: the best credit here
  kOutcome,     // +1 on every frame of a success, -1 of a failure: no step-level credit at all
};

// How a round picks the distillation objective.
enum class ObjectiveRule {
  kFixed,   // MethodSpec::objective every round
  kRouter,  // PR-CFG or FACD from the incoming success rate (policy/router.h), every round
};

struct MethodSpec {
  std::string name;          // in run.methods / --methods and the run folder
  std::string display_name;  // in the report's main table ("PACE", "ReCAP", ...)
  int report_order = 0;      // position in the report's tables, ascending
  bool round0_only = false;  // the shared round-0 SFT policy: no rounds of its own
  std::optional<CriticVariant> critic;  // the critic trained on D_R each round; none: no critic, no labels
  ObjectiveRule objective_rule = ObjectiveRule::kFixed;
  PolicyObjective objective = PolicyObjective::kSft;  // with ObjectiveRule::kFixed
  TrainingSet training_set = TrainingSet::kLatestRound;
  CreditOrigin credit_origin = CreditOrigin::kCritic;
  std::vector<std::string> compared_with;  // the report's exact tests: this method against these
  bool critic_figure = false;              // the report draws its critic's Figure-1 curves
  // [run] curriculum_ablation distils both PR-CFG and FACD every round for this method (paper
  // Table 3 ablates PACE's curriculum; the critic ablations route as PACE does and skip it).
  bool curriculum_ablated = false;

  bool uses_router() const { return objective_rule == ObjectiveRule::kRouter; }
};

// Every method, in report order.
const std::vector<MethodSpec>& method_specs();
// The spec of `name`; an unknown name is a pace::Error naming `key` and listing the methods.
const MethodSpec& method_spec(const std::string& name, const std::string& key = "methods");
// nullptr for an unknown name.
const MethodSpec* find_method_spec(const std::string& name);

}  // namespace pace::loop

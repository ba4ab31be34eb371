// The method registry: see methods.h. One entry per method.
#include "loop/methods.h"

#include "core/error.h"

namespace pace::loop {

namespace {

MethodSpec named_method(std::string name, std::string display, int order) {
  MethodSpec m;
  m.name = std::move(name);
  m.display_name = std::move(display);
  m.report_order = order;
  return m;
}

MethodSpec critic_method(std::string name, std::string display, int order, CriticVariant variant) {
  MethodSpec m = named_method(std::move(name), std::move(display), order);
  m.critic = variant;
  m.objective_rule = ObjectiveRule::kRouter;
  return m;
}

MethodSpec filtered_bc(std::string name, std::string display, int order, TrainingSet set) {
  MethodSpec m = named_method(std::move(name), std::move(display), order);
  m.training_set = set;
  return m;
}

std::vector<MethodSpec> make_method_specs() {
  std::vector<MethodSpec> specs;
  {
    MethodSpec sft;  // the round-0 policy: the paper's SFT rows
    sft.name = "sft";
    sft.display_name = "SFT";
    sft.report_order = 0;
    sft.round0_only = true;
    specs.push_back(sft);
  }
  // Behaviour cloning on the demos and every successful rollout so far.
  specs.push_back(filtered_bc("filtered-bc", "Filtered BC", 1, TrainingSet::kSuccessfulSoFar));
  {
    // ReCAP: the base critic alone (the paper's "Raw Critic"), its indicator objective.
    MethodSpec recap = critic_method("recap", "ReCAP", 2, CriticVariant::kRaw);
    recap.objective_rule = ObjectiveRule::kFixed;
    recap.objective = PolicyObjective::kRecap;
    recap.critic_figure = true;
    specs.push_back(recap);
  }
  {
    MethodSpec pace = critic_method("pace", "PACE", 3, CriticVariant::kFull);
    pace.compared_with = {"recap", "sft"};
    pace.critic_figure = true;
    pace.curriculum_ablated = true;
    specs.push_back(pace);
  }
  // Critic ablations: PACE with one part of the critic removed.
  specs.push_back(critic_method("pace-no-motion", "PACE w/o motion", 4, CriticVariant::kNoMotion));
  specs.push_back(critic_method("pace-no-phase", "PACE w/o phase", 5, CriticVariant::kNoPhase));
  specs.push_back(critic_method("pace-no-progress", "PACE w/o progress", 6, CriticVariant::kNoProgress));
  specs.push_back(critic_method("pace-no-temporal", "PACE w/o temporal", 7, CriticVariant::kNoTemporal));
  // Filtered BC like-for-like: the episodes PACE distils on (demos + Delta_R), successes only.
  specs.push_back(filtered_bc("filtered-bc-latest", "Filtered BC (Delta_R)", 8, TrainingSet::kSuccessfulLatest));
  {
    // Bounds on what credit can buy: PACE's critic, router and distillation, with its labels'
    // credit replaced by the simulator's privileged progress, or by the outcome alone.
    MethodSpec privileged = critic_method("pace-privileged", "PACE (privileged credit)", 9, CriticVariant::kFull);
    privileged.credit_origin = CreditOrigin::kPrivileged;
    specs.push_back(privileged);
    MethodSpec outcome = critic_method("pace-outcome", "PACE (outcome credit)", 10, CriticVariant::kFull);
    outcome.credit_origin = CreditOrigin::kOutcome;
    specs.push_back(outcome);
    // The same critic's credit read from its phase and progress heads instead of C_hat: in the
    // credit leaderboard they rank steps better than C_hat (docs/credit-eval.md).
    MethodSpec heads = critic_method("pace-heads", "PACE (phase-progress credit)", 11, CriticVariant::kFull);
    heads.credit_origin = CreditOrigin::kCriticHeads;
    specs.push_back(heads);
  }
  return specs;
}

}  // namespace

const std::vector<MethodSpec>& method_specs() {
  static const std::vector<MethodSpec> specs = make_method_specs();
  return specs;
}

const MethodSpec* find_method_spec(const std::string& name) {
  for (const auto& m : method_specs()) {
    if (m.name == name) return &m;
  }
  return nullptr;
}

const MethodSpec& method_spec(const std::string& name, const std::string& key) {
  if (const MethodSpec* m = find_method_spec(name)) return *m;
  std::string list;
  for (const auto& m : method_specs()) list += (list.empty() ? "" : ", ") + m.name;
  throw Error("unknown method '" + name + "' (valid: " + list + ")", {"", "", key});
}

}  // namespace pace::loop

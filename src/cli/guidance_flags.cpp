#include "cli/guidance_flags.h"

namespace pace::cli {

bool GuidanceFlags::any() const {
  return !kind.empty() || eta_option->count() || eta_plus_option->count() || eta_minus_option->count();
}

GuidanceRule GuidanceFlags::rule(PolicyObjective objective, const GuidanceRule& stored,
                                 const std::string& checkpoint) const {
  GuidanceOverrides overrides;
  overrides.kind = kind;
  if (eta_option->count()) overrides.eta = eta;
  if (eta_plus_option->count()) overrides.eta_plus = eta_plus;
  if (eta_minus_option->count()) overrides.eta_minus = eta_minus;
  return override_guidance(guidance_for(objective, stored), overrides, checkpoint);
}

void add_guidance_flags(CLI::App* cmd, GuidanceFlags& flags, const std::string& scope) {
  cmd->add_option("--guidance", flags.kind, scope + "none, prcfg or facd (default: that of the policy's objective)");
  flags.eta_option = cmd->add_option("--eta", flags.eta, scope + "PR-CFG guidance weight, eq (15) (default: the policy's)");
  flags.eta_plus_option =
      cmd->add_option("--eta-plus", flags.eta_plus, scope + "FACD positive weight, eq (17) (default: the policy's)");
  flags.eta_minus_option =
      cmd->add_option("--eta-minus", flags.eta_minus, scope + "FACD negative weight, eq (17) (default: the policy's)");
}

}  // namespace pace::cli

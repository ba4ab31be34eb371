#pragma once
// The guidance flags that `pace policy eval` and `pace sim collect --policy` share: --guidance,
// --eta, --eta-plus, --eta-minus, overriding what the policy's objective samples with.
#include <CLI/CLI.hpp>
#include <string>

#include "policy/policy_config.h"

namespace pace::cli {

struct GuidanceFlags {
  std::string kind;
  double eta = 1.0, eta_plus = 1.0, eta_minus = 0.5;
  CLI::Option *eta_option = nullptr, *eta_plus_option = nullptr, *eta_minus_option = nullptr;

  // Whether any of the four flags was given.
  bool any() const;
  // The guidance of the policy's objective (guidance_for, as the loop samples it) with the given
  // flags applied; a bad kind or weight is a pace::Error naming `checkpoint` and the flag.
  GuidanceRule rule(PolicyObjective objective, const GuidanceRule& stored, const std::string& checkpoint) const;
};

// `scope` prefixes each flag's help text (e.g. "policy only: ").
void add_guidance_flags(CLI::App* cmd, GuidanceFlags& flags, const std::string& scope = "");

}  // namespace pace::cli

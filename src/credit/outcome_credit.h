#pragma once
// Outcome-only credit: +1 on every frame of a successful episode, -1 on every frame of a failed
// one, labelled by credit/'s rule (task-wise quantiles, protection, the rho_fail cap). No step
// is told apart from another of its episode: the baseline that step-level credit must beat
// through the same distillation (the loop's pace-outcome method).
#include <string>

#include "credit/credit_labelling.h"

namespace pace {

// Replaces the credit and the conditions of `labelling` (every episode of the store at
// `data_path`) by the outcome's; the critic's own columns stay; the attribute credit_source
// says "outcome".
void use_outcome_credit(CreditLabelling& labelling, const std::string& data_path, const CreditConfig& config);

}  // namespace pace

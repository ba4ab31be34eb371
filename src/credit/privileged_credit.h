#pragma once
// Credit from the simulator's privileged progress: a diagnostic upper bound for the critic's
// credit, not part of the method (the paper's critic never sees privileged state).
//
// The potential of frame t is o_t = (phase_t + q_t) / num_phases, where q_t is the task's
// privileged progress estimate within the phase (the store's `progress_external`, the
// stand-in for the paper's VLM estimate; 1 once the task has succeeded). It stands for a
// remaining cost C_o(t) = L_task * (1 - o_t), L_task the mean length of the store's successful
// episodes of that task (the task's step limit when none succeeded), and the credit is eq
// (10) with C_o in place of C_hat: s_t = C_o(t) - (sum_{i<k} gamma^i + gamma^k C_o(t+k)),
// ending on the terminal cost of eq (1) when the window reaches the episode's end. Its
// conditions follow the same task-wise thresholds and protection (assign_conditions).
//
// What it answers: whether distillation can turn good credit into a better policy at all.
// If labels from this credit do not lift the policy above SFT, the critic is not the
// bottleneck; if they do, the critic's credit is.
//
//   CreditLabelling l = label_episodes(critic, "critic.pt", "rollouts.h5", config);
//   use_privileged_progress_credit(l, "rollouts.h5", config, critic.cost_model());
#include <string>
#include <vector>

#include "credit/credit_labelling.h"
#include "targets/target_labels.h"

namespace pace {

// C_o(t) of one episode (see above). An episode without progress_external, or with a
// phase outside [0, num_phases), is a pace::Error naming it.
std::vector<double> privileged_progress_cost(const Episode& episode, double typical_length);

// Replaces the credit and the conditions of `labelling` (every episode of the store at
// `data_path`) by those of C_o: the "credit" column and the conditions change, a
// "cost_privileged" column is added, the critic's own columns (cost_hat, cost_raw, ...) stay.
// The thresholds attribute and "credit_source" record it.
void use_privileged_progress_credit(CreditLabelling& labelling, const std::string& data_path,
                                    const CreditConfig& config, const RemainingCostModel& costs);

}  // namespace pace

#pragma once
// Credit from phase and progress: eq (10) computed on the remaining cost that a phase-progress
// potential implies, instead of on the critic's corrected cost C_hat.
//
// The potential of frame t is o_t = (phase_t + q_t) / K, q_t the progress within the phase
// and K the task's phases; it stands for the remaining cost C_o(t) = L_task (1 - o_t), L_task
// the mean length of the labelled store's successful episodes of that task (the step limit
// when none succeeded), and s_t = C_o(t) - (sum_{i<k} gamma^i + gamma^k C_o(t+k)), ending on
// the terminal cost of eq (1) when the window reaches the episode's end. The conditions follow
// from s_t exactly as from eq (10) (task-wise thresholds, protection: assign_conditions).
// Two sources of (phase, q):
//   - predicted ([credit] source = "phase_progress"): the critic's own phase and progress
//     heads (phase_pred, progress_pred), which read the critic's observations only. A
//     deviation from the paper, whose eq (10) uses C_hat: on this benchmark C_hat's H-step
//     differences rank frames almost independently of progress (Spearman 0.0-0.26 against
//     the privileged credit below), the heads' 0.49-0.65 (docs/experiments.md, 2026-12-14
//     session 5).
//   - privileged (`pace credit label --credit-from privileged-progress`): the simulator's
//     phase and progress estimate (the store's `phase` and `progress_external`), a diagnostic
//     upper bound that no policy-side component may use.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "credit/credit_labelling.h"
#include "targets/target_labels.h"

namespace pace {

// L_task per task of `episodes`: the mean num_samples of its successes; without one its
// step limit, or its longest episode when the step limit is unknown.
std::map<int64_t, double> typical_success_lengths(const std::vector<EpisodeInfo>& episodes);

// C_o(t) for one episode from its per-frame phase and within-phase progress. A length
// mismatch, a phase outside [0, num_phases) or a non-finite progress is a pace::Error naming
// `episode` and `progress_key`.
std::vector<double> potential_cost(const std::vector<int16_t>& phase, const std::vector<float>& progress,
                                   int64_t num_phases, double typical_length, const std::string& episode,
                                   const std::string& progress_key);

// C_o from the store's privileged phase and progress_external (an Error without them).
std::vector<double> privileged_progress_cost(const Episode& episode, double typical_length);

// Replaces the credit and the conditions of `labelling` (every episode of the store at
// `data_path`) by those of the privileged C_o: the "credit" column and the conditions change,
// a "cost_privileged" column is added, the critic's own columns (cost_hat, ...) stay; the
// attribute credit_source says "privileged_progress".
void use_privileged_progress_credit(CreditLabelling& labelling, const std::string& data_path,
                                    const CreditConfig& config, const RemainingCostModel& costs);

}  // namespace pace

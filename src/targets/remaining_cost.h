#pragma once
// Remaining-cost targets with survival cost, eq (1)-(2) of the PACE paper.
//
// Frames t = 0..T-1 each carry the action taken there and a survival cost c_t = 1; the
// episode terminates after frame T-1 with terminal cost c_term = 0 on success, C_fail on
// failure (eq 1). Then (eq 2)
//   y_t = sum_{s=t}^{T-1} gamma^(s-t) + gamma^(T-t) c_term,   so y_{T-1} = 1 + gamma c_term.
// A failure's target therefore counts the cost already accumulated plus the penalty, not the
// truncation length as remaining time.
#include <cstdint>
#include <string>
#include <vector>

#include "data/episode.h"

namespace pace {

struct CostConfig {
  double gamma = 1.0;    // discount; the paper and RECAP re-implementations use 1.0
  double c_fail = -1.0;  // failure penalty; < 0 means "the task's step limit"
};

// eq (1)
double terminal_cost(bool success, double c_fail);
// eq (2) for every frame, computed by the backward recursion y_t = 1 + gamma y_{t+1},
// y_T = c_term.
std::vector<double> remaining_cost_targets(int64_t num_samples, bool success, double gamma,
                                           double c_fail);
// The C_fail to use for an episode: config value when set, else the episode's step limit;
// neither known is a pace::Error naming the task.
double resolve_c_fail(const CostConfig& config, const EpisodeInfo& info);
// The largest target an episode of this task can have: a failure of step_limit frames,
// sum_{s<L} gamma^s + gamma^L C_fail (L = step limit, or the longest observed episode).
double max_remaining_cost(int64_t max_length, double gamma, double c_fail);

}  // namespace pace

#pragma once
// Synthetic episodes for the critic tests, built in memory.
#include <cmath>
#include <string>
#include <vector>

#include "core/rng.h"
#include "critic/critic_config.h"
#include "data/episode.h"
#include "targets/phase_progress.h"

namespace pace::critic_test {

inline Episode blank_episode(int64_t T, int64_t task_id, bool success, int64_t step_limit, int64_t num_phases,
                             int64_t state_dim) {
  Episode e;
  e.info.num_samples = T;
  e.info.task_id = task_id;
  e.info.task_name = "task_" + std::to_string(task_id);
  e.info.instruction = task_id == 0 ? "put the red block in the basket" : "open the top drawer";
  e.info.success = success;
  e.info.source = EpisodeSource::kRollout;
  e.info.step_limit = step_limit;
  e.info.num_phases = num_phases;
  e.actions = NdArray<float>({T, kActionDim}, 0.0f);
  e.float_obs[kObsState] = NdArray<float>({T, state_dim}, 0.0f);
  e.phase.assign(static_cast<size_t>(T), 0);
  return e;
}

inline void finish_labels(Episode& e) { e.progress = progress_labels(e.phase, e.info.success, {}); }

// "Out and back": the state's first coordinate rises 0 -> 1 over phase 0 (P frames) and
// returns 1 -> 0 over phase 1 (P frames). Every single frame is ambiguous between the two
// phases (the same position recurs before and after the turn), only its motion differs, and
// the remaining cost is P(2 - x) on the way out but P x on the way back.
inline Episode out_and_back(int64_t P, Rng& rng) {
  const int64_t T = 2 * P;
  Episode e = blank_episode(T, 0, true, 80, 2, 2);
  for (int64_t t = 0; t < T; ++t) {
    const double x = t < P ? static_cast<double>(t) / P : 2.0 - static_cast<double>(t) / P;
    e.float_obs[kObsState].at(t, 0) = static_cast<float>(x + rng.normal(0.0, 0.005));
    e.float_obs[kObsState].at(t, 1) = static_cast<float>(rng.normal(0.0, 0.1));  // a distractor
    e.phase[static_cast<size_t>(t)] = t < P ? 0 : 1;
  }
  finish_labels(e);
  return e;
}

// Two tasks with three phases each; successes move along a path to its end, failures stall
// partway and run into the step limit (C_fail = step limit). The state shows the position,
// the task and a visible sign of the coming failure (e.g. a badly seated grasp), so outcome
// and remaining time are learnable from the observations and their context.
inline Episode progress_task(int64_t task_id, bool success, Rng& rng) {
  const int64_t step_limit = 80;
  const int64_t T = success ? rng.integer(40, 70) : step_limit;
  const double stall_at = success ? 1.0 : rng.uniform(0.4, 0.7);
  const int64_t moving = success ? T : static_cast<int64_t>(rng.integer(30, 50));
  Episode e = blank_episode(T, task_id, success, step_limit, 3, 3);
  for (int64_t t = 0; t < T; ++t) {
    const double x = t < moving ? stall_at * static_cast<double>(t) / moving : stall_at;
    e.float_obs[kObsState].at(t, 0) = static_cast<float>(x + rng.normal(0.0, 0.005));
    e.float_obs[kObsState].at(t, 1) = static_cast<float>(task_id);
    e.float_obs[kObsState].at(t, 2) = static_cast<float>((success ? 0.0 : 1.0) + rng.normal(0.0, 0.1));
    e.phase[static_cast<size_t>(t)] = static_cast<int16_t>(std::min(2.0, std::floor(3.0 * x)));
  }
  finish_labels(e);
  return e;
}

// A small configuration for tests: same architecture, narrower, fewer epochs.
inline CriticConfig small_config(CriticVariant variant) {
  CriticConfig c;
  c.variant = variant;
  c.frame_dim = 32;
  c.encoder.vector_hidden = 32;
  c.encoder.key_embed = 32;
  c.window_radius = 5;
  c.temporal_layers = 1;
  c.temporal_heads = 2;
  c.temporal_ff = 64;
  c.motion_dim = 32;
  c.hidden_dim = 32;
  c.base_hidden = 64;
  c.correction_hidden = 32;
  c.num_bins = 101;
  c.chunk_len = 32;
  c.chunks_per_batch = 8;
  c.eval_chunk_len = 64;
  c.seed = 7;
  return c;
}

}  // namespace pace::critic_test

#pragma once
// Accumulates one episode frame by frame from an Env: the observations it was asked to make,
// the action applied, the phase from the task's predicates and the task's privileged progress
// estimate (progress_external); on finish, progress from pace::progress_labels.
#include <cstdint>

#include "data/episode.h"
#include "sim/env.h"

namespace pace::sim {

class EpisodeRecorder {
 public:
  // Starts an episode of env's task; call after env.reset() (or env.restore()).
  void begin(const Env& env, EpisodeSource source, int64_t seed);
  // Records the current observation of env with the action about to be applied.
  void record(const Env& env, const float* action);
  // Finishes with env's success; fills phase-derived progress.
  Episode finish(const Env& env);
  int64_t length() const { return static_cast<int64_t>(episode_.actions.rows()); }

 private:
  Episode episode_;
};

}  // namespace pace::sim

#pragma once
// N environments stepped together on a thread pool (envpool style: batching and threads
// live here; an Env knows nothing of threads and the VecEnv nothing of tasks). Each slot
// is stepped by one task of the pool; results do not depend on the number of threads.
#include <cstdint>
#include <memory>
#include <vector>

#include "core/thread_pool.h"
#include "sim/env.h"

namespace pace::sim {

class VecEnv {
 public:
  // num_threads 0: one per slot, at most the hardware's count.
  VecEnv(std::vector<std::unique_ptr<Env>> envs, size_t num_threads = 0);

  size_t size() const { return envs_.size(); }
  Env& env(size_t slot) { return *envs_.at(slot); }
  const Env& env(size_t slot) const { return *envs_.at(slot); }
  size_t num_threads() const { return pool_.size(); }

  // Resets the slots listed (init_states[i] for slots[i]) in parallel.
  void reset(const std::vector<size_t>& slots, const std::vector<int64_t>& init_states);
  // Restores the slots listed to frame steps[i] of the episode from init_states[i] that
  // applies actions[i] ([steps[i] * kActionSize]), in parallel (Env::restore).
  void restore(const std::vector<size_t>& slots, const std::vector<int64_t>& init_states,
               const std::vector<const float*>& actions, const std::vector<int64_t>& steps);
  // Steps the active slots; actions is [size() * kActionSize] row-major, inactive rows are
  // ignored. results[i] is filled for active slots. An Env's pace::Error is rethrown.
  void step(const std::vector<float>& actions, const std::vector<bool>& active, std::vector<StepResult>& results);

 private:
  std::vector<std::unique_ptr<Env>> envs_;
  ThreadPool pool_;
};

}  // namespace pace::sim

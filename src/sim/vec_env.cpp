#include "sim/vec_env.h"

#include <algorithm>
#include <thread>

#include "core/error.h"

namespace pace::sim {

namespace {
size_t threads_for(size_t slots, size_t requested) {
  if (requested > 0) return requested;
  size_t hw = std::max<size_t>(1, std::thread::hardware_concurrency());
  return std::max<size_t>(1, std::min(slots, hw));
}
}  // namespace

VecEnv::VecEnv(std::vector<std::unique_ptr<Env>> envs, size_t num_threads)
    : envs_(std::move(envs)), pool_(threads_for(envs_.size(), num_threads)) {
  if (envs_.empty()) throw Error("VecEnv needs at least one environment");
}

void VecEnv::reset(const std::vector<size_t>& slots, const std::vector<int64_t>& init_states) {
  if (slots.size() != init_states.size()) throw Error("VecEnv::reset: slots and init_states differ in length");
  pool_.parallel_for(slots.size(), [&](size_t i) { envs_.at(slots[i])->reset(init_states[i]); });
}

void VecEnv::restore(const std::vector<size_t>& slots, const std::vector<int64_t>& init_states,
                     const std::vector<const float*>& actions, const std::vector<int64_t>& steps) {
  if (slots.size() != init_states.size() || slots.size() != actions.size() || slots.size() != steps.size()) {
    throw Error("VecEnv::restore: slots, init_states, actions and steps differ in length");
  }
  pool_.parallel_for(slots.size(), [&](size_t i) { envs_.at(slots[i])->restore(init_states[i], actions[i], steps[i]); });
}

void VecEnv::step(const std::vector<float>& actions, const std::vector<bool>& active,
                  std::vector<StepResult>& results) {
  if (actions.size() != envs_.size() * kActionSize) {
    throw Error("VecEnv::step: " + std::to_string(actions.size()) + " action values for " +
                std::to_string(envs_.size()) + " environments of " + std::to_string(kActionSize));
  }
  if (active.size() != envs_.size()) throw Error("VecEnv::step: active mask has the wrong length");
  results.resize(envs_.size());
  pool_.parallel_for(envs_.size(), [&](size_t i) {
    if (!active[i]) return;
    results[i] = envs_[i]->step(actions.data() + i * kActionSize, kActionSize);
  });
}

}  // namespace pace::sim

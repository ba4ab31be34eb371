#include "sim/action_source.h"

#include "core/error.h"

namespace pace::sim {

ExpertActionSource::ExpertActionSource(std::vector<const Env*> envs, ExpertSettings settings)
    : envs_(std::move(envs)), settings_(settings), experts_(envs_.size()) {}

void ExpertActionSource::begin_episode(size_t slot, const EpisodeStart& start) {
  experts_.at(slot) = envs_.at(slot)->task().make_expert(settings_, start.seed);
}

void ExpertActionSource::act(const std::vector<size_t>& slots, const std::vector<const Observation*>&,
                             std::vector<float>& actions) {
  actions.assign(slots.size() * kActionSize, 0.0f);
  for (size_t i = 0; i < slots.size(); ++i) {
    const size_t slot = slots[i];
    if (!experts_.at(slot)) throw Error("expert asked to act before its episode began");
    const Env& env = *envs_[slot];
    std::vector<float> a = experts_[slot]->act(env.world(), env.phase());
    std::copy(a.begin(), a.end(), actions.begin() + static_cast<long>(i * kActionSize));
  }
}

}  // namespace pace::sim

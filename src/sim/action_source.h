#pragma once
// Where collect's actions come from. The policy layer plugs a learned policy in by deriving
// from ActionSource (sim never depends on it); `--policy expert` uses ExpertActionSource.
#include <cstdint>
#include <memory>
#include <vector>

#include "data/episode.h"
#include "sim/env.h"
#include "sim/expert.h"

namespace pace::sim {

// What a source is told when a slot starts an episode.
struct EpisodeStart {
  int64_t task_id = -1;
  std::string task_name;
  std::string instruction;
  int64_t init_state = -1;
  uint64_t seed = 0;  // the episode's own seed (noise, sampling)
  int64_t start_step = 0;  // the episode's step the source takes over at (a restored frame; 0 otherwise)
};

class ActionSource {
 public:
  virtual ~ActionSource() = default;
  // Demo for a scripted expert, rollout for a policy.
  virtual EpisodeSource source() const = 0;
  virtual void begin_episode(size_t slot, const EpisodeStart& start) = 0;
  // One batched call per control step. observations[i] belongs to slot slots[i];
  // actions is resized to slots.size() * kActionSize, row i for slots[i].
  virtual void act(const std::vector<size_t>& slots, const std::vector<const Observation*>& observations,
                   std::vector<float>& actions) = 0;
};

// The task's scripted expert per slot, reading privileged state from the envs it is given.
class ExpertActionSource : public ActionSource {
 public:
  // envs[slot] must outlive this source.
  ExpertActionSource(std::vector<const Env*> envs, ExpertSettings settings);
  EpisodeSource source() const override { return EpisodeSource::kDemo; }
  void begin_episode(size_t slot, const EpisodeStart& start) override;
  void act(const std::vector<size_t>& slots, const std::vector<const Observation*>& observations,
           std::vector<float>& actions) override;

 private:
  std::vector<const Env*> envs_;
  ExpertSettings settings_;
  std::vector<std::unique_ptr<Expert>> experts_;
};

}  // namespace pace::sim

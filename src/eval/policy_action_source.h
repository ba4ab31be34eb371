#pragma once
// A trained pace::Policy as the simulator's sim::ActionSource: the place a learned policy
// plugs into `sim::collect_episodes` (rollouts for evaluation and for the next round's data).
//
// Each slot executes an action chunk (config().chunk_len x 7) open-loop for the policy's
// config().execute_steps control steps, then replans. All slots that need a new chunk on a
// control step are sampled together in one Policy::act call over a pseudo-episode holding one
// frame per slot. Torch-free header.
//
//   auto policy = std::make_shared<const Policy>(Policy::load("policy.pt"));
//   sim::ActionSourceFactory factory = make_policy_action_source_factory(policy, rule, "policy.pt");
//   sim::collect_episodes(options, factory, sink);
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "nn/visual_features.h"
#include "policy/policy.h"
#include "sim/action_source.h"
#include "sim/collect.h"
#include "sim/env.h"

namespace pace::eval {

// The observation keys (with per-frame shapes) an Env built with `options` produces; with an
// encoder whose camera the envs render at its size, also obs/features [feature_dim], computed
// on the fly by PolicyActionSource as `pace data features` computes them from stored frames.
std::vector<ObsKeyInfo> env_observation_keys(const sim::EnvOptions& options,
                                             const nn::VisualFeatureEncoder* encoder = nullptr);

// pace::Error naming `checkpoint` when the policy reads an observation the environments do
// not produce (e.g. images from state-only envs: "run with --obs rgb") or with another shape.
void check_policy_runs_on(const Policy& policy, const sim::EnvOptions& options, const std::string& checkpoint = "",
                          const nn::VisualFeatureEncoder* encoder = nullptr);

// Environment options from a command line's `--obs` text: "state", "rgb", "state+rgb", or
// "auto": exactly what `policy` reads (state only when policy is null). image_size 0: the
// size of the policy's images, else 64. Bad text is a pace::Error naming --obs.
// With an encoder and a policy that reads obs/features, "auto" also renders the encoder's
// camera at the encoder's size.
sim::EnvOptions env_options_from_text(const std::string& obs, int image_size, const Policy* policy = nullptr,
                                      const nn::VisualFeatureEncoder* encoder = nullptr);

// How the policy's sampling noise is drawn for a batch of replanning slots.
enum class RolloutNoise {
  kBatch,  // one seed per Policy::act call, from the seeds and steps of all its slots (the default)
  // One seed per slot from its episode seed and its absolute episode step (EpisodeStart::
  // start_step + steps taken): two slots with the same seed at the same step draw the same
  // noise whatever their batch partners, so continuations from frames t and t + H of one
  // episode can share it (`pace credit eval --shared-noise`).
  kPerRow,
};

class PolicyActionSource : public sim::ActionSource {
 public:
  // envs[slot] must outlive this source; all of them run the same task with the same options.
  // The guidance rule and the observation layout are checked here (pace::Error naming
  // `checkpoint`), before any step is taken.
  // `encoder`: the frozen visual encoder whose features a policy that reads obs/features
  // gets, from the envs' frames of its camera.
  PolicyActionSource(std::shared_ptr<const Policy> policy, const GuidanceRule& rule,
                     std::vector<const sim::Env*> envs, const std::string& checkpoint = "",
                     RolloutNoise noise = RolloutNoise::kBatch,
                     std::shared_ptr<const nn::VisualFeatureEncoder> encoder = nullptr);

  EpisodeSource source() const override { return EpisodeSource::kRollout; }
  void begin_episode(size_t slot, const sim::EpisodeStart& start) override;
  void act(const std::vector<size_t>& slots, const std::vector<const sim::Observation*>& observations,
           std::vector<float>& actions) override;

  // Counters for tests and benchmarks: Policy::act calls made, and chunks sampled in them.
  int64_t policy_calls() const { return policy_calls_; }
  int64_t chunks_sampled() const { return chunks_sampled_; }
  int replan_steps() const { return replan_steps_; }

 private:
  struct Slot {
    bool started = false;
    uint64_t seed = 0;       // the episode's seed (EpisodeStart::seed)
    int64_t step = 0;        // control steps taken in this episode
    int64_t start_step = 0;  // the episode step the source took over at
    int cursor = 0;          // next row of `chunk` to execute
    std::vector<float> chunk;  // [chunk_len * 7], empty: replan on the next step
  };
  // The seed of one batched Policy::act call, from the episode seeds and step counts of the
  // slots it samples for (so the same episodes at the same steps draw the same noise).
  uint64_t batch_seed(const std::vector<size_t>& replan_slots) const;
  // RolloutNoise::kPerRow: the seed of one slot's chunk.
  uint64_t row_seed(size_t slot) const;

  std::shared_ptr<const Policy> policy_;
  GuidanceRule rule_;
  RolloutNoise noise_ = RolloutNoise::kBatch;
  std::vector<const sim::Env*> envs_;
  std::string checkpoint_;
  std::shared_ptr<const nn::VisualFeatureEncoder> encoder_;
  NdArray<uint8_t> frames_;  // the replanning rows' frames of the encoder's camera
  int chunk_len_ = 0;
  int replan_steps_ = 0;
  std::vector<Slot> slots_;
  Episode batch_;  // reused pseudo-episode: info and per-key arrays, one frame per replanning slot
  int64_t policy_calls_ = 0;
  int64_t chunks_sampled_ = 0;
};

// A factory for sim::collect_episodes. Checks the guidance rule against the trained branches
// now (so FACD guidance on a PR-CFG policy fails before any environment is built) and the
// observation layout when the envs are known.
sim::ActionSourceFactory make_policy_action_source_factory(std::shared_ptr<const Policy> policy,
                                                           const GuidanceRule& rule,
                                                           const std::string& checkpoint = "",
                                                           RolloutNoise noise = RolloutNoise::kBatch,
                                                           std::shared_ptr<const nn::VisualFeatureEncoder> encoder = nullptr);

// What a command line needs to roll a policy out: the environments' options from `obs`
// ("auto": what the policy reads, env_options_from_text) and the factory, both checked (the
// observations, the guidance) before any environment is built.
struct PolicyRollouts {
  sim::EnvOptions env;
  sim::ActionSourceFactory factory;
};
PolicyRollouts policy_rollouts(std::shared_ptr<const Policy> policy, const GuidanceRule& rule,
                               const std::string& checkpoint, const std::string& obs, int image_size,
                               std::shared_ptr<const nn::VisualFeatureEncoder> encoder = nullptr);

}  // namespace pace::eval

#pragma once
// A trained GLC-Critic with everything needed to use it on data: configuration, task set,
// observation layout and the remaining-cost model (gamma, C_fail, normaliser). Torch-free
// header (the model lives behind a pointer), so the CLI and the credit layer can use it.
//
//   Critic critic = Critic::train_files({"demos.h5"}, config, /*progress_bar=*/true);
//   critic.save("critic.pt");
//   Critic loaded = Critic::load("critic.pt");
//   CriticPrediction p = loaded.predict(episode);   // per frame, return units
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "critic/critic_config.h"
#include "critic/critic_metrics.h"
#include "data/episode.h"
#include "data/episode_store.h"
#include "nn/observation_layout.h"
#include "targets/target_labels.h"

namespace pace::dist {
class ProcessGroup;
}

namespace pace {

struct CriticPrediction {
  std::vector<double> cost_raw;       // C_raw, return units
  std::vector<double> cost_hat;       // C_hat, return units (= C_raw for the raw variant)
  std::vector<double> cost_raw_norm;  // in [0,1] units of the normaliser
  std::vector<double> cost_hat_norm;
  std::vector<int16_t> phase_pred;    // argmax z, -1 without a phase head
  std::vector<float> progress_pred;   // p, NaN without a progress head
};

struct CriticEpochLog {
  int stage = 1;
  int epoch = 0;             // 1-based within the stage
  double train_loss = 0.0;
  double valid_loss = 0.0;   // NaN when there is no validation episode
  double valid_mae = 0.0;    // return units: C_raw in stage 1, C_hat in stage 2
  bool improved = false;     // best validation loss so far in this stage
};

// Episodes from one file (or built in memory): `file` names them in errors.
struct CriticSource {
  std::string file;
  Dataset dataset;
};

class Critic {
 public:
  // Trains both stages. Split: a source's mask/valid demos are validation (mask/train, when
  // present, the training set, else the rest); sources without masks are split per task by
  // config.seed with config.valid_fraction.
  // With `group` (data-parallel), every rank calls it with the same sources and config; each
  // evaluates its share of every batch and all return the one-process critic up to float
  // summation order (with dropout 0, the default: dropout masks are drawn per rank).
  static Critic train(const std::vector<CriticSource>& sources, const CriticConfig& config, bool progress_bar = false,
                      dist::ProcessGroup* group = nullptr);
  static Critic train_files(const std::vector<std::string>& paths, const CriticConfig& config,
                            bool progress_bar = false, dist::ProcessGroup* group = nullptr);
  // What train_files trains on: the stores read with the observation keys the config encodes,
  // each offering the first one's layout (else a pace::Error naming the file, demo and key).
  static std::vector<CriticSource> read_sources(const std::vector<std::string>& paths, const CriticConfig& config);
  static Critic load(const std::string& path);  // pace::Error naming the file on any mismatch
  void save(const std::string& path) const;     // weights + JSON, atomically

  const CriticConfig& config() const;
  const RemainingCostModel& cost_model() const;
  const nn::ObservationLayout& layout() const;
  const std::vector<CriticTask>& tasks() const;
  const std::vector<CriticEpochLog>& training_log() const;
  // Seconds the last train() spent in the gradient all-reduce (0 in one process; not saved).
  double all_reduce_s() const;
  int64_t all_reduce_steps() const;  // optimiser steps that went through it
  // "<file>#<demo>" of the validation episodes used in training.
  const std::vector<std::string>& validation_episodes() const;

  // Which parts of a store to read for this critic (images only when it encodes them).
  ReadOptions read_options() const;
  // Every episode's task must be one of the critic's, with the observation keys and shapes
  // the critic reads; else one pace::Error naming the file, the demo and the key.
  void check_compatible(const EpisodeReader& reader) const;
  void check_compatible(const Episode& episode, const std::string& file = "") const;
  CriticPrediction predict(const Episode& episode) const;
  std::vector<CriticPrediction> predict(const std::vector<const Episode*>& episodes, const std::string& file = "") const;

  struct Impl;

 private:
  explicit Critic(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<Impl> impl_;
};

// Targets, predictions and phases of episodes for compute_critic_metrics (return units).
std::vector<CriticEpisodeResult> critic_episode_results(const Critic& critic, const std::vector<const Episode*>& episodes,
                                                        const std::string& file = "");

}  // namespace pace

#pragma once
// A trained flow-matching policy with everything needed to use it: configuration,
// observation layout, action statistics, and which condition branches were trained.
// Torch-free header (the model lives behind a pointer), so the CLI, the loop and the
// evaluation can use it without LibTorch.
//
//   PolicyTrainRequest req;  req.data_path = "round1.h5";  req.labels_path = "labels.h5";
//   req.config.objective = PolicyObjective::kPrcfg;
//   Policy policy = Policy::train_files(req);
//   policy.save("policy.pt");
//   Policy loaded = Policy::load("policy.pt");
//   std::vector<float> chunk = loaded.act(episode, t, rule, seed);  // [H * 7], action units
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "data/episode.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "nn/observation_layout.h"
#include "policy/policy_config.h"

namespace pace::dist {
class ProcessGroup;
}

namespace pace {

struct PolicyTrainLog {
  int step = 0;                 // 1-based optimiser step
  double loss = 0.0;
  double unconditional = 0.0;   // mean L_FM of the g = none terms
  double conditional = 0.0;     // mean L_FM of the g != none terms (NaN if none in the batch)
};

struct PolicyTrainSummary {
  int64_t frames = 0;
  int64_t episodes = 0;
  int64_t positive_frames = 0;  // labels' condition == positive
  int64_t negative_frames = 0;
  // Non-empty when a thin branch made the objective fall back (PolicyConfig::min_branch_fraction):
  // e.g. "facd -> prcfg: 612 positive and 17 negative frames of 7005 (...)".
  std::string fallback;
  std::vector<PolicyTrainLog> log;  // every log_every steps and the last
  double train_s = 0.0;             // wall time of the optimiser steps
  double all_reduce_s = 0.0;        // of which in the gradient all-reduce (0 in one process)
};

struct PolicyTrainRequest {
  std::string data_path;
  std::string labels_path;  // empty: no labels (sft only)
  std::string init_path;    // empty: fresh weights
  PolicyConfig config;
  bool progress_bar = false;
  int log_every = 100;
  // Data-parallel training: every rank runs train() with the same request and data; each
  // evaluates its contiguous share of every global batch of config.batch_size and the
  // gradients are summed, so the result is the one-process result up to float summation
  // order, whatever the number of ranks. Null: one process.
  std::shared_ptr<dist::ProcessGroup> group;
};
// A request over data in memory: `data_name` and `labels_name` name them in errors.
PolicyTrainRequest policy_train_request(const PolicyConfig& config, const std::string& data_name = "",
                                        const std::string& labels_name = "");

class Policy {
 public:
  // Opens the store (and labels, checked with check_labels_match), then trains. Bad input is
  // one pace::Error: an objective that needs labels without labels, labels not matching the
  // data, an init checkpoint whose observation or action layout differs from the data's.
  static Policy train_files(const PolicyTrainRequest& request, PolicyTrainSummary* summary = nullptr);
  // The same over data in memory; `labels` may be null for sft. `init` continues from a
  // trained policy (its architecture, normalisation and trained branches are kept). The
  // request's data_path and labels_path only name the data in errors; its init_path is unused.
  static Policy train(const Dataset& data, const PolicyTrainRequest& request, const LabelsFile* labels = nullptr,
                      const Policy* init = nullptr, PolicyTrainSummary* summary = nullptr);
  static Policy load(const std::string& path);  // pace::Error naming the file on any mismatch
  void save(const std::string& path) const;     // weights + config JSON, atomically

  const PolicyConfig& config() const;
  const nn::ObservationLayout& layout() const;
  const ConditionBranches& trained() const;
  // Objectives of every round this policy went through, oldest first.
  const std::vector<std::string>& objective_history() const;
  std::vector<float> action_mean() const;
  std::vector<float> action_std() const;
  // The JSON stored in the checkpoint.
  std::string to_json() const;

  // Which parts of a store to read for this policy.
  ReadOptions read_options() const;
  // The store's episodes must offer the layout's keys and shapes; else a pace::Error.
  void check_compatible(const EpisodeReader& reader) const;
  void check_compatible(const Episode& episode, const std::string& file = "") const;

  // Samples action chunks for the frames `frames` of `episode` (observations of those frames),
  // K = config().flow_steps Euler steps, noise from `seed`. Returns [frames.size()][H * 7] in
  // action units. The guidance rule must only need trained branches (else a pace::Error).
  std::vector<std::vector<float>> act(const Episode& episode, const std::vector<int64_t>& frames,
                                      const GuidanceRule& rule, uint64_t seed) const;
  // The same with one seed per frame: row i's noise depends on row_seeds[i] alone, so a row
  // samples the same chunk whatever else is in the batch (up to the BLAS's rounding for
  // another batch size). Used where two rollouts should share their noise (`pace credit eval`).
  std::vector<std::vector<float>> act(const Episode& episode, const std::vector<int64_t>& frames,
                                      const GuidanceRule& rule, const std::vector<uint64_t>& row_seeds) const;

  struct Impl;

 private:
  explicit Policy(std::shared_ptr<Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<Impl> impl_;
};

}  // namespace pace

#pragma once
// Tiny policies for the rollout tests: a few noiseless expert demos of one benchmark task and
// a flow policy trained on them for a handful of steps (enough to run, not to succeed).
#include <memory>
#include <string>
#include <vector>

#include "data/episode_store.h"
#include "data/labels_store.h"
#include "policy/policy.h"
#include "sim/action_source.h"
#include "sim/collect.h"
#include "support/synthetic_episode.h"

namespace pace::testing_support {

// stove_pot: the benchmark task with the shortest expert episodes among the early ids.
inline constexpr int64_t kRolloutTask = 3;

inline sim::ActionSourceFactory expert_factory() {
  return [](const std::vector<const sim::Env*>& envs) {
    return std::make_unique<sim::ExpertActionSource>(envs, sim::ExpertSettings{});
  };
}

// Writes `episodes` noiseless expert demos of kRolloutTask (init states 0..) to `path`.
inline Dataset expert_demos(const std::string& path, int64_t episodes) {
  sim::CollectOptions options;
  options.task_ids = {kRolloutTask};
  options.episodes_per_task = episodes;
  options.seed = 3;
  options.num_threads = 1;
  EpisodeWriter writer = EpisodeWriter::create(path, sim::sim_env_args(options.env));
  sim::collect_episodes(options, expert_factory(), [&](const Episode& e) { writer.add(e); });
  writer.commit();
  return load_dataset(path);
}

inline PolicyConfig tiny_policy_config(PolicyObjective objective) {
  PolicyConfig c;
  c.objective = objective;
  c.obs_dim = 16;
  c.encoder.vector_hidden = 16;
  c.encoder.key_embed = 16;
  c.encoder.image_channels = 4;
  c.hidden = {32};
  c.chunk_len = 10;
  c.execute_steps = 5;
  c.flow_steps = 4;
  c.steps = 20;
  c.batch_size = 32;
  c.seed = 1;
  c.threads = 1;
  return c;
}

// Conditions cycling none / positive / negative over every frame (for prcfg / facd training).
inline LabelsFile cycling_labels(const Dataset& data) {
  LabelsFile labels;
  for (const Episode& e : data.episodes) {
    EpisodeLabels l;
    std::vector<int16_t> c(static_cast<size_t>(e.length()));
    for (size_t t = 0; t < c.size(); ++t) c[t] = static_cast<int16_t>(t % 3);
    l.ints["condition"] = c;
    labels.episodes[e.info.name] = l;
  }
  return labels;
}

inline Policy train_tiny_policy(const Dataset& data, PolicyObjective objective) {
  const PolicyConfig config = tiny_policy_config(objective);
  if (objective == PolicyObjective::kSft) return Policy::train(data, policy_train_request(config, "demos.h5"));
  const LabelsFile labels = cycling_labels(data);
  return Policy::train(data, policy_train_request(config, "demos.h5", "labels.h5"), &labels);
}

// A policy that reads agentview images only (synthetic 16x16 episodes).
inline Policy train_image_policy() {
  Dataset data;
  for (int64_t i = 0; i < 2; ++i) {
    Episode e = make_episode(12, i + 1, true, 16, kRolloutTask);
    e.info.name = "demo_" + std::to_string(i);
    data.episodes.push_back(e);
  }
  PolicyConfig config = tiny_policy_config(PolicyObjective::kSft);
  config.encoder.obs_keys = {kObsAgentviewRgb};
  config.steps = 3;
  return Policy::train(data, policy_train_request(config, "images.h5"));
}

}  // namespace pace::testing_support

#include "sim/collect.h"

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>
#include <thread>

#include "core/error.h"
#include "core/progress.h"
#include "core/rng.h"
#include "data/episode_store.h"
#include "sim/geometry.h"
#include "sim/rollout_video.h"
#include "sim/tasks/tasks.h"
#include "sim/vec_env.h"
#include "targets/phase_progress.h"

namespace pace::sim {

void EpisodeRecorder::begin(const Env& env, EpisodeSource source, int64_t seed) {
  episode_ = Episode{};
  EpisodeInfo& info = episode_.info;
  info.task_id = env.task_id();
  info.task_name = env.task().name();
  info.instruction = env.task().instruction();
  info.source = source;
  info.seed = seed;
  info.init_state = env.init_state();
  info.step_limit = env.task().step_limit();
  info.num_phases = env.task().num_phases();
  episode_.actions = NdArray<float>({0, kActionDim});
  const EnvOptions& o = env.options();
  if (o.state) {
    episode_.float_obs[kObsState] = NdArray<float>({0, kStateSize});
    episode_.float_obs[kObsProprio] = NdArray<float>({0, kProprioSize});
  }
  const int64_t s = o.image_size;
  if (o.agentview_rgb) episode_.image_obs[kObsAgentviewRgb] = NdArray<uint8_t>({0, s, s, 3});
  if (o.eye_in_hand_rgb) episode_.image_obs[kObsEyeInHandRgb] = NdArray<uint8_t>({0, s, s, 3});
}

void EpisodeRecorder::record(const Env& env, const float* action) {
  const Observation& obs = env.observation();
  episode_.actions.push_row(action);
  if (env.options().state) {
    episode_.float_obs[kObsState].push_row(obs.state.data());
    episode_.float_obs[kObsProprio].push_row(obs.proprio.data());
  }
  if (env.options().agentview_rgb) episode_.image_obs[kObsAgentviewRgb].push_row(obs.agentview_rgb.data());
  if (env.options().eye_in_hand_rgb) episode_.image_obs[kObsEyeInHandRgb].push_row(obs.eye_in_hand_rgb.data());
  episode_.phase.push_back(static_cast<int16_t>(env.phase()));
  episode_.progress_external.push_back(env.phase_progress());
}

Episode EpisodeRecorder::finish(const Env& env) {
  episode_.info.success = env.success();
  episode_.info.num_samples = episode_.actions.rows();
  episode_.progress = progress_labels(episode_.phase, episode_.info.success, episode_.progress_external);
  return std::move(episode_);
}

uint64_t episode_seed(uint64_t seed, int64_t task_id, int64_t episode) {
  // Kept below 2^63 so that it survives the store's int64 attribute.
  return Rng(seed).split((static_cast<uint64_t>(task_id) << 40) ^ static_cast<uint64_t>(episode)).seed() >> 1;
}

std::string sim_env_args(const EnvOptions& options) {
  nlohmann::json j;
  j["env_name"] = "pace_sim";
  j["type"] = "pace_sim";
  j["env_kwargs"] = {{"control_freq_hz", 1.0 / (geom::kTimestep_s * geom::kSubsteps)},
                     {"substeps", geom::kSubsteps},
                     {"timestep_s", geom::kTimestep_s},
                     {"state", options.state},
                     {"agentview_rgb", options.agentview_rgb},
                     {"eye_in_hand_rgb", options.eye_in_hand_rgb},
                     {"image_size", options.image_size}};
  return j.dump();
}

CollectSummary collect_episodes(const CollectOptions& options, const ActionSourceFactory& make_source,
                                const std::function<void(const Episode&)>& sink, ProgressBar* progress) {
  if (options.episodes_per_task <= 0) throw Error("episodes per task must be positive");
  if (options.first_init_state < 0) throw Error("first init state must be >= 0");
  if (options.task_ids.empty()) throw Error("no task to collect");
  const size_t hw = std::max<size_t>(1, std::thread::hardware_concurrency());
  const size_t threads = options.num_threads > 0 ? options.num_threads : hw;
  const size_t num_envs = std::min<size_t>(options.num_envs > 0 ? options.num_envs : threads,
                                           static_cast<size_t>(options.episodes_per_task));
  CollectSummary summary;
  for (int64_t task_id : options.task_ids) {
    auto task = make_task(task_id);
    std::vector<std::unique_ptr<Env>> envs;
    for (size_t i = 0; i < num_envs; ++i) envs.push_back(std::make_unique<Env>(task, task_id, options.env));
    VecEnv vec(std::move(envs), std::min(threads, num_envs));
    std::vector<const Env*> env_ptrs;
    for (size_t i = 0; i < vec.size(); ++i) env_ptrs.push_back(&vec.env(i));
    std::unique_ptr<ActionSource> source = make_source(env_ptrs);
    if (!source) throw Error("the action source factory returned nothing");

    std::vector<int64_t> slot_episode(vec.size(), -1);
    std::vector<EpisodeRecorder> recorders(vec.size());
    std::map<int64_t, Episode> finished;  // waiting to be written in order
    int64_t next_episode = 0, next_to_write = 0, task_successes = 0;
    auto start_episodes = [&]() {
      std::vector<size_t> slots;
      std::vector<int64_t> inits;
      for (size_t s = 0; s < vec.size(); ++s) {
        if (slot_episode[s] < 0 && next_episode < options.episodes_per_task) {
          slot_episode[s] = next_episode++;
          slots.push_back(s);
          inits.push_back(options.first_init_state + slot_episode[s]);
        }
      }
      vec.reset(slots, inits);
      for (size_t s : slots) {
        const uint64_t seed = episode_seed(options.seed, task_id, slot_episode[s]);
        EpisodeStart start{task_id, task->name(), task->instruction(), vec.env(s).init_state(), seed};
        source->begin_episode(s, start);
        recorders[s].begin(vec.env(s), source->source(), static_cast<int64_t>(seed));
      }
    };
    start_episodes();
    std::vector<float> batch_actions, all_actions(vec.size() * kActionSize, 0.0f);
    std::vector<StepResult> results;
    while (next_to_write < options.episodes_per_task) {
      std::vector<size_t> slots;
      std::vector<const Observation*> observations;
      std::vector<bool> active(vec.size(), false);
      for (size_t s = 0; s < vec.size(); ++s) {
        if (slot_episode[s] < 0) continue;
        slots.push_back(s);
        observations.push_back(&vec.env(s).observation());
        active[s] = true;
      }
      if (!slots.empty()) {
        source->act(slots, observations, batch_actions);
        if (batch_actions.size() != slots.size() * kActionSize) {
          throw Error("the action source returned " + std::to_string(batch_actions.size()) + " values for " +
                      std::to_string(slots.size()) + " environments");
        }
        for (size_t i = 0; i < slots.size(); ++i) {
          const float* a = batch_actions.data() + i * kActionSize;
          recorders[slots[i]].record(vec.env(slots[i]), a);
          std::copy(a, a + kActionSize, all_actions.begin() + static_cast<long>(slots[i] * kActionSize));
        }
        vec.step(all_actions, active, results);
        for (size_t s : slots) {
          if (!vec.env(s).done()) continue;
          Episode episode = recorders[s].finish(vec.env(s));
          summary.frames += episode.length();
          finished.emplace(slot_episode[s], std::move(episode));
          slot_episode[s] = -1;
        }
      }
      while (finished.count(next_to_write)) {
        // Counted as written, not as finished, so the bar's "success k/n" never has k > n.
        task_successes += finished.at(next_to_write).info.success ? 1 : 0;
        sink(finished.at(next_to_write));
        finished.erase(next_to_write);
        ++next_to_write;
        ++summary.episodes;
        if (progress) {
          progress->set_postfix("success " + std::to_string(summary.successes + task_successes) + "/" +
                                std::to_string(summary.episodes));
          progress->advance();
        }
      }
      start_episodes();
    }
    summary.successes += task_successes;
    summary.task_successes.push_back(task_successes);
  }
  return summary;
}

CollectSummary collect_to_store(const std::string& path, const CollectOptions& options,
                                const ActionSourceFactory& make_source, int64_t round, ProgressBar* progress,
                                RolloutFilmer* filmer) {
  EpisodeWriter writer = EpisodeWriter::create(path, sim_env_args(options.env));
  CollectSummary summary = collect_episodes(
      options, make_source,
      [&](const Episode& e) {
        Episode copy = e;
        copy.info.round = round;
        copy.info.name = writer.add(copy);
        if (filmer) filmer->offer(copy);
      },
      progress);
  writer.commit();
  return summary;
}

ActionSourceFactory expert_factory(const ExpertSettings& settings) {
  return
      [settings](const std::vector<const Env*>& envs) { return std::make_unique<ExpertActionSource>(envs, settings); };
}

size_t policy_batch_envs(int64_t episodes_per_task) {
  return std::min<size_t>(kPolicyBatchEnvs, static_cast<size_t>(std::max<int64_t>(episodes_per_task, 1)));
}

}  // namespace pace::sim

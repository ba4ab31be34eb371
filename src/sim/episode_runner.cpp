#include "sim/episode_runner.h"

#include <algorithm>
#include <cstring>
#include <map>
#include <thread>
#include <tuple>

#include "core/error.h"
#include "sim/episode_recorder.h"
#include "sim/tasks/tasks.h"
#include "sim/vec_env.h"

namespace pace::sim {

namespace {

void check_job(const EpisodeJob& job) {
  const ErrorContext where{"", job.episode, ""};
  if (job.init_state < 0) throw Error("an episode needs an init state >= 0, got " + std::to_string(job.init_state), where);
  if (job.frame < 0) throw Error("an episode's start frame must be >= 0, got " + std::to_string(job.frame), where);
  if (job.frame > 0 && !job.actions) {
    throw Error("an episode restored at frame " + std::to_string(job.frame) + " needs the recorded actions", where);
  }
}

void check_restored(const Env& env, const EpisodeJob& job) {
  if (!job.expected_state) return;
  const std::vector<float>& state = env.observation().state;
  if (state.size() != static_cast<size_t>(kStateSize)) {
    throw Error("a restored episode with an expected state needs environments that observe the state");
  }
  // Bitwise, not within a tolerance: the simulator is deterministic, so any difference means
  // the episode was not recorded by this benchmark (or by another version of it).
  if (std::memcmp(state.data(), job.expected_state, state.size() * sizeof(float)) != 0) {
    size_t i = 0;
    while (i < state.size() && std::memcmp(&state[i], &job.expected_state[i], sizeof(float)) == 0) ++i;
    throw Error("replaying the recorded actions from init state " + std::to_string(job.init_state) +
                    " does not reproduce the recorded obs/state at frame " + std::to_string(job.frame) + " (value " +
                    std::to_string(i) + ": " + std::to_string(job.expected_state[i]) + " recorded, " +
                    std::to_string(state[i]) + " replayed): the episode was not collected by this simulator",
                {"", job.episode, "obs/state"});
  }
}

// The restored frames saved for reuse: the last `capacity` distinct (init state, recording,
// frame) keys. The same key means the same state: the simulator is deterministic and the
// recording's actions are the same memory.
class RestoredFrames {
 public:
  explicit RestoredFrames(size_t capacity) : capacity_(std::max<size_t>(1, capacity)) {}
  const EnvSnapshot* find(const EpisodeJob& job) const {
    auto it = saved_.find(key(job));
    return it == saved_.end() ? nullptr : &it->second;
  }
  void save(const EpisodeJob& job, const Env& env) {
    const Key k = key(job);
    if (saved_.count(k)) return;
    if (order_.size() == capacity_) {
      spare_ = std::move(saved_.at(order_.front()));  // its buffers are reused
      saved_.erase(order_.front());
      order_.erase(order_.begin());
    }
    env.save(spare_);
    saved_.emplace(k, std::move(spare_));
    order_.push_back(k);
  }

 private:
  using Key = std::tuple<int64_t, const float*, int64_t>;
  static Key key(const EpisodeJob& job) { return {job.init_state, job.actions, job.frame}; }
  size_t capacity_;
  std::map<Key, EnvSnapshot> saved_;
  std::vector<Key> order_;  // oldest first
  EnvSnapshot spare_;
};

}  // namespace

RunnerStats run_episodes(int64_t task_id, const EnvOptions& env_options, const std::vector<EpisodeJob>& jobs,
                         const ActionSourceFactory& make_source, const RunnerOptions& options,
                         const std::function<void(FinishedEpisode&&)>& sink) {
  RunnerStats stats;
  if (jobs.empty()) return stats;
  if (options.num_envs == 0) throw Error("the episode runner needs at least one environment");
  for (const EpisodeJob& job : jobs) check_job(job);
  auto task = make_task(task_id);
  const size_t num_envs = std::min(options.num_envs, jobs.size());
  const size_t hw = std::max<size_t>(1, std::thread::hardware_concurrency());
  const size_t threads = std::min(options.num_threads > 0 ? options.num_threads : hw, num_envs);
  std::vector<std::unique_ptr<Env>> envs;
  for (size_t i = 0; i < num_envs; ++i) envs.push_back(std::make_unique<Env>(task, task_id, env_options));
  VecEnv vec(std::move(envs), threads);
  std::vector<const Env*> env_ptrs;
  for (size_t i = 0; i < vec.size(); ++i) env_ptrs.push_back(&vec.env(i));
  std::unique_ptr<ActionSource> source = make_source(env_ptrs);
  if (!source) throw Error("the action source factory returned nothing");

  std::vector<int64_t> slot_job(vec.size(), -1);  // index into jobs, -1 free
  std::vector<EpisodeRecorder> recorders(options.record ? vec.size() : 0);
  std::map<size_t, FinishedEpisode> finished;  // waiting to be handed over in job order
  size_t next_job = 0, next_to_hand = 0;

  RestoredFrames restored(vec.size());
  // Free slots take the next jobs in slot order; fresh starts are reset, restored frames are
  // replayed once (in parallel) and every other job of the same frame copies the replay.
  auto start_jobs = [&]() {
    // Copies of frames saved before (loaded first, before this round's saves can evict them)
    // and of frames this round replays (loaded after their replay).
    std::vector<size_t> reset_slots, replay_slots, copy_saved, copy_replayed, started;
    std::vector<int64_t> reset_inits, replay_inits, replay_frames;
    std::vector<const float*> replay_actions;
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_job[s] >= 0 || next_job >= jobs.size()) continue;
      slot_job[s] = static_cast<int64_t>(next_job);
      const EpisodeJob& job = jobs[next_job++];
      started.push_back(s);
      if (job.frame == 0) {
        reset_slots.push_back(s);
        reset_inits.push_back(job.init_state);
        continue;
      }
      auto same_frame = [&](size_t r) {
        const EpisodeJob& other = jobs[static_cast<size_t>(slot_job[r])];
        return other.init_state == job.init_state && other.actions == job.actions && other.frame == job.frame;
      };
      if (restored.find(job)) {
        copy_saved.push_back(s);
      } else if (std::any_of(replay_slots.begin(), replay_slots.end(), same_frame)) {
        copy_replayed.push_back(s);
      } else {
        replay_slots.push_back(s);
        replay_inits.push_back(job.init_state);
        replay_actions.push_back(job.actions);
        replay_frames.push_back(job.frame);
      }
    }
    if (!reset_slots.empty()) vec.reset(reset_slots, reset_inits);
    auto load_copies = [&](const std::vector<size_t>& slots) {
      for (size_t s : slots) vec.env(s).load(*restored.find(jobs[static_cast<size_t>(slot_job[s])]));
      stats.copies += static_cast<int64_t>(slots.size());
    };
    load_copies(copy_saved);
    if (!replay_slots.empty()) {
      try {
        vec.restore(replay_slots, replay_inits, replay_actions, replay_frames);
      } catch (const Error& e) {
        std::string episodes;  // restored together: name them all
        for (size_t s : replay_slots)
          episodes += (episodes.empty() ? "" : ",") + jobs[static_cast<size_t>(slot_job[s])].episode;
        throw Error(e.message(), {"", episodes, "actions"});
      }
      for (size_t i = 0; i < replay_slots.size(); ++i) {
        restored.save(jobs[static_cast<size_t>(slot_job[replay_slots[i]])], vec.env(replay_slots[i]));
        stats.replayed_steps += replay_frames[i];
      }
      stats.replays += static_cast<int64_t>(replay_slots.size());
    }
    load_copies(copy_replayed);
    for (size_t s : started) {
      const EpisodeJob& job = jobs[static_cast<size_t>(slot_job[s])];
      check_restored(vec.env(s), job);
      source->begin_episode(s, {task_id, task->name(), task->instruction(), job.init_state, job.seed, job.frame});
      if (options.record) recorders[s].begin(vec.env(s), source->source(), static_cast<int64_t>(job.seed));
    }
  };
  // Slots whose episode ended (a frame restored onto success or the step limit included).
  auto finish_done = [&]() {
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_job[s] < 0 || !vec.env(s).done()) continue;
      const size_t j = static_cast<size_t>(slot_job[s]);
      FinishedEpisode f;
      f.job = j;
      f.outcome.end_step = vec.env(s).steps();
      f.outcome.steps = f.outcome.end_step - jobs[j].frame;
      f.outcome.success = vec.env(s).success();
      if (options.record) f.episode = recorders[s].finish(vec.env(s));
      finished.emplace(j, std::move(f));
      slot_job[s] = -1;
    }
  };
  std::vector<float> batch_actions, all_actions(vec.size() * kActionSize, 0.0f);
  std::vector<StepResult> results;
  while (next_to_hand < jobs.size()) {
    start_jobs();
    finish_done();
    std::vector<size_t> slots;
    std::vector<const Observation*> observations;
    std::vector<bool> active(vec.size(), false);
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_job[s] < 0) continue;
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
        if (options.record) recorders[slots[i]].record(vec.env(slots[i]), a);
        std::copy(a, a + kActionSize, all_actions.begin() + static_cast<long>(slots[i] * kActionSize));
      }
      vec.step(all_actions, active, results);
      finish_done();
    }
    for (auto it = finished.find(next_to_hand); it != finished.end(); it = finished.find(next_to_hand)) {
      sink(std::move(it->second));
      finished.erase(it);
      ++next_to_hand;
    }
  }
  return stats;
}

std::vector<EpisodeOutcome> run_episode_outcomes(int64_t task_id, const EnvOptions& env,
                                                 const std::vector<EpisodeJob>& jobs,
                                                 const ActionSourceFactory& make_source, RunnerOptions options,
                                                 const std::function<void()>& on_finished, RunnerStats* stats) {
  options.record = false;
  std::vector<EpisodeOutcome> outcomes(jobs.size());
  const RunnerStats run = run_episodes(task_id, env, jobs, make_source, options, [&](FinishedEpisode&& f) {
    outcomes[f.job] = f.outcome;
    if (on_finished) on_finished();
  });
  if (stats) *stats = run;
  return outcomes;
}

}  // namespace pace::sim

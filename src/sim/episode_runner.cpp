#include "sim/episode_runner.h"

#include <algorithm>
#include <cstring>
#include <map>
#include <thread>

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

}  // namespace

void run_episodes(int64_t task_id, const EnvOptions& env_options, const std::vector<EpisodeJob>& jobs,
                  const ActionSourceFactory& make_source, const RunnerOptions& options,
                  const std::function<void(FinishedEpisode&&)>& sink) {
  if (jobs.empty()) return;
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

  // Free slots take the next jobs in slot order; fresh starts are reset, the others restored.
  auto start_jobs = [&]() {
    std::vector<size_t> reset_slots, restore_slots;
    std::vector<int64_t> reset_inits, restore_inits, restore_frames;
    std::vector<const float*> restore_actions;
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_job[s] >= 0 || next_job >= jobs.size()) continue;
      slot_job[s] = static_cast<int64_t>(next_job);
      const EpisodeJob& job = jobs[next_job++];
      if (job.frame == 0) {
        reset_slots.push_back(s);
        reset_inits.push_back(job.init_state);
      } else {
        restore_slots.push_back(s);
        restore_inits.push_back(job.init_state);
        restore_actions.push_back(job.actions);
        restore_frames.push_back(job.frame);
      }
    }
    if (!reset_slots.empty()) vec.reset(reset_slots, reset_inits);
    if (!restore_slots.empty()) {
      try {
        vec.restore(restore_slots, restore_inits, restore_actions, restore_frames);
      } catch (const Error& e) {
        std::string episodes;  // restored together: name them all
        for (size_t s : restore_slots)
          episodes += (episodes.empty() ? "" : ",") + jobs[static_cast<size_t>(slot_job[s])].episode;
        throw Error(e.message(), {"", episodes, "actions"});
      }
    }
    for (size_t s = 0; s < vec.size(); ++s) {
      if (slot_job[s] < 0) continue;
      const bool started_now = std::find(reset_slots.begin(), reset_slots.end(), s) != reset_slots.end() ||
                               std::find(restore_slots.begin(), restore_slots.end(), s) != restore_slots.end();
      if (!started_now) continue;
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
}

std::vector<EpisodeOutcome> run_episode_outcomes(int64_t task_id, const EnvOptions& env,
                                                 const std::vector<EpisodeJob>& jobs,
                                                 const ActionSourceFactory& make_source, RunnerOptions options,
                                                 const std::function<void()>& on_finished) {
  options.record = false;
  std::vector<EpisodeOutcome> outcomes(jobs.size());
  run_episodes(task_id, env, jobs, make_source, options, [&](FinishedEpisode&& f) {
    outcomes[f.job] = f.outcome;
    if (on_finished) on_finished();
  });
  return outcomes;
}

}  // namespace pace::sim

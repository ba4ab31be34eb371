// The one episode runner (sim/episode_runner.h): collection and continuations are its
// clients. Recorded jobs from initial states give the episodes the scripted expert makes on
// its own; restored jobs reproduce the recorded state bit for bit (and refuse a foreign one);
// results are handed over in job order and do not depend on the number of threads or envs.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/error.h"
#include "sim/action_source.h"
#include "sim/collect.h"
#include "sim/episode_runner.h"
#include "sim/env.h"
#include "sim/tasks/tasks.h"
#include "sim_test_util.h"

namespace pace::sim {
namespace {

constexpr int64_t kTask = 0;

ActionSourceFactory expert(double noise) {
  return [noise](const std::vector<const Env*>& envs) {
    ExpertSettings settings;
    settings.noise = noise;
    return std::make_unique<ExpertActionSource>(envs, settings);
  };
}

std::vector<FinishedEpisode> run_recorded(const std::vector<EpisodeJob>& jobs, size_t envs, size_t threads,
                                          double noise = 0.5) {
  std::vector<FinishedEpisode> out;
  run_episodes(kTask, {}, jobs, expert(noise), {envs, threads, true}, [&](FinishedEpisode&& f) { out.push_back(std::move(f)); });
  return out;
}

TEST(EpisodeRunner, HandsEpisodesOverInJobOrderWhateverTheEnvsAndThreads) {
  std::vector<EpisodeJob> jobs;
  for (int64_t e = 0; e < 5; ++e) jobs.push_back(EpisodeJob::from_init_state(e, 100 + static_cast<uint64_t>(e)));
  const auto one = run_recorded(jobs, 1, 1);
  const auto three = run_recorded(jobs, 3, 2);
  ASSERT_EQ(one.size(), jobs.size());
  ASSERT_EQ(three.size(), jobs.size());
  for (size_t j = 0; j < jobs.size(); ++j) {
    EXPECT_EQ(one[j].job, j);
    EXPECT_EQ(three[j].job, j);
    // The expert's noise comes from the job's seed alone, so the batch layout changes nothing.
    EXPECT_EQ(one[j].episode.actions.values, three[j].episode.actions.values) << "job " << j;
    EXPECT_EQ(one[j].episode.info.init_state, jobs[j].init_state);
    EXPECT_EQ(one[j].outcome.steps, one[j].episode.length());
    EXPECT_EQ(one[j].outcome.end_step, one[j].episode.length());
    EXPECT_EQ(one[j].outcome.success, one[j].episode.info.success);
  }
}

TEST(EpisodeRunner, RecordsWhatCollectWrites) {
  CollectOptions options;
  options.task_ids = {kTask};
  options.episodes_per_task = 3;
  options.seed = 7;
  options.num_envs = 2;
  options.num_threads = 1;
  std::vector<Episode> collected;
  ExpertSettings settings;
  settings.noise = 0.5;
  collect_episodes(options, expert_factory(settings), [&](const Episode& e) { collected.push_back(e); });
  std::vector<EpisodeJob> jobs;
  for (int64_t e = 0; e < 3; ++e) jobs.push_back(EpisodeJob::from_init_state(e, episode_seed(7, kTask, e)));
  const auto runner = run_recorded(jobs, 2, 1);
  ASSERT_EQ(collected.size(), 3u);
  for (size_t j = 0; j < 3; ++j) {
    EXPECT_EQ(collected[j].actions.values, runner[j].episode.actions.values);
    EXPECT_EQ(collected[j].phase, runner[j].episode.phase);
  }
}

TEST(EpisodeRunner, RestoredJobsReproduceTheRecordedStateAndRefuseAForeignOne) {
  const auto recorded = run_recorded({EpisodeJob::from_init_state(2, 5)}, 1, 1, 1.0);
  const Episode& e = recorded.at(0).episode;
  const int64_t t = e.length() / 2;
  std::vector<float> state(e.float_obs.at(kObsState).row(t), e.float_obs.at(kObsState).row(t) + kStateSize);
  const EpisodeJob job = EpisodeJob::restored(e.info.init_state, e.actions.row(0), t, 1, state.data(), "demo_0");
  auto outcomes = run_episode_outcomes(kTask, {}, {job}, expert(0.0), {1, 1});
  ASSERT_EQ(outcomes.size(), 1u);
  EXPECT_EQ(outcomes[0].end_step, t + outcomes[0].steps);
  state[kProprioSize] += 1e-6f;  // an object moved by a micrometre
  try {
    run_episode_outcomes(kTask, {}, {job}, expert(0.0), {1, 1});
    FAIL() << "a state that does not replay must be an error";
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("does not reproduce the recorded obs/state"), std::string::npos)
        << err.what();
  }
}

// Continuations of one frame replay it once and start the others from its snapshot: the
// episodes are those that each job gives when run alone (replayed), and the stats count one
// replay per distinct frame while the frame stays among the last num_envs saved.
TEST(EpisodeRunner, ContinuationsOfOneFrameReplayItOnceAndMatchSeparateReplays) {
  const auto recorded = run_recorded({EpisodeJob::from_init_state(2, 5)}, 1, 1, 1.0);
  const Episode& e = recorded.at(0).episode;
  ASSERT_GE(e.length(), 40);
  const int64_t a = e.length() / 4, b = e.length() / 2;
  std::vector<EpisodeJob> jobs;
  for (uint64_t n = 0; n < 4; ++n) jobs.push_back(EpisodeJob::restored(2, e.actions.row(0), a, 10 + n));
  for (uint64_t n = 0; n < 4; ++n) jobs.push_back(EpisodeJob::restored(2, e.actions.row(0), b, 20 + n));
  std::vector<FinishedEpisode> shared;
  const RunnerStats stats = run_episodes(kTask, {}, jobs, expert(0.5), {3, 2, true},
                                         [&](FinishedEpisode&& f) { shared.push_back(std::move(f)); });
  // Three slots take a, a, a (one replay, two copies); then a (saved), b (replayed), b, b.
  EXPECT_EQ(stats.replays, 2);
  EXPECT_EQ(stats.copies, 6);
  EXPECT_EQ(stats.replayed_steps, a + b);
  ASSERT_EQ(shared.size(), jobs.size());
  for (size_t j = 0; j < jobs.size(); ++j) {
    const auto alone = run_recorded({jobs[j]}, 1, 1, 0.5);
    EXPECT_EQ(shared[j].episode.actions.values, alone.at(0).episode.actions.values) << "job " << j;
    EXPECT_EQ(shared[j].episode.float_obs.at(kObsState).values, alone.at(0).episode.float_obs.at(kObsState).values)
        << "job " << j;
    EXPECT_EQ(shared[j].outcome.end_step, alone.at(0).outcome.end_step) << "job " << j;
  }
  // One environment keeps one frame: a, a, b, a replays a, b and a again.
  RunnerStats one;
  run_episode_outcomes(kTask, {}, {jobs[0], jobs[1], jobs[4], jobs[2]}, expert(0.5), {1, 1}, {}, &one);
  EXPECT_EQ(one.replays, 3);
  EXPECT_EQ(one.copies, 1);
  EXPECT_EQ(one.replayed_steps, a + b + a);
}

TEST(EpisodeRunner, AFrameRestoredOntoTheEndHasNothingLeftToRun) {
  const auto recorded = run_recorded({EpisodeJob::from_init_state(1, 3)}, 1, 1, 0.0);
  const Episode& e = recorded.at(0).episode;
  ASSERT_TRUE(e.info.success);
  // Replaying every recorded action ends on the recorded success: zero steps remain.
  const auto outcomes =
      run_episode_outcomes(kTask, {}, {EpisodeJob::restored(1, e.actions.row(0), e.length(), 9)}, expert(0.0), {1, 1});
  EXPECT_EQ(outcomes.at(0).steps, 0);
  EXPECT_TRUE(outcomes.at(0).success);
  EXPECT_EQ(outcomes.at(0).end_step, e.length());
}

TEST(EpisodeRunner, BadJobsAreOneErrorBeforeAnythingRuns) {
  EXPECT_THROW(run_episode_outcomes(kTask, {}, {EpisodeJob::from_init_state(-1, 0)}, expert(0.0), {1, 1}), Error);
  EXPECT_THROW(run_episode_outcomes(kTask, {}, {EpisodeJob::restored(0, nullptr, 5, 0)}, expert(0.0), {1, 1}), Error);
  EXPECT_THROW(run_episode_outcomes(kTask, {}, {EpisodeJob::from_init_state(0, 0)}, expert(0.0), {0, 1}), Error);
  EXPECT_TRUE(run_episode_outcomes(kTask, {}, {}, expert(0.0), {1, 1}).empty());
}

}  // namespace
}  // namespace pace::sim

// Rollout evaluation: scoring (SR, AvgT) against hand counts, the scripted expert through the
// evaluator (SR = 1 on its fixed states, independent of learning), a trained policy's rollouts
// deterministic for a seed and independent of the thread count, and the replanning cadence.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "data/episode_store.h"
#include "eval/policy_action_source.h"
#include "eval/rollout_evaluation.h"
#include "rollout_test_policy.h"
#include "sim/tasks/tasks.h"

namespace pace::eval {
namespace {

namespace fs = std::filesystem;
using testing_support::kRolloutTask;

const fs::path dir = testing_support::scratch_dir("rollout_eval");

// Trained once per program: a few seconds on one thread.
struct Policies {
  std::shared_ptr<const Policy> sft, prcfg;
};
const Policies& policies() {
  static const Policies p = [] {
    Dataset demos = testing_support::expert_demos((dir / "demos.h5").string(), 3);
    Policies out;
    out.sft = std::make_shared<const Policy>(testing_support::train_tiny_policy(demos, PolicyObjective::kSft));
    out.prcfg = std::make_shared<const Policy>(testing_support::train_tiny_policy(demos, PolicyObjective::kPrcfg));
    return out;
  }();
  return p;
}

EpisodeInfo info(int64_t task, int64_t init_state, bool success, int64_t length) {
  EpisodeInfo e;
  e.task_id = task;
  e.task_name = "task_" + std::to_string(task);
  e.init_state = init_state;
  e.success = success;
  e.num_samples = length;
  return e;
}

TEST(ScoreEpisodes, TaskMeanSuccessRateAndPooledAvgT) {
  // Task 2: 3 of 4 succeed (lengths 100, 200, 300); task 5: 1 of 2 (length 50). Given out of
  // init-state order: scoring sorts them.
  std::vector<EpisodeInfo> infos = {info(2, 11, true, 200), info(5, 1, false, 520), info(2, 10, true, 100),
                                    info(2, 13, false, 520), info(5, 0, true, 50), info(2, 12, true, 300)};
  EvalResult r = score_episodes({5, 2}, infos);
  ASSERT_EQ(r.tasks.size(), 2u);
  EXPECT_EQ(r.tasks[0].task_id, 5);
  EXPECT_EQ(r.tasks[1].task_id, 2);
  EXPECT_EQ(r.tasks[1].trials, 4);
  EXPECT_EQ(r.tasks[1].successes, 3);
  EXPECT_DOUBLE_EQ(r.tasks[1].success_rate, 0.75);
  EXPECT_DOUBLE_EQ(r.tasks[1].avg_t_steps, 200.0);
  EXPECT_EQ(r.tasks[1].init_states, (std::vector<int64_t>{10, 11, 12, 13}));
  EXPECT_EQ(r.tasks[1].success, (std::vector<uint8_t>{1, 1, 1, 0}));
  EXPECT_EQ(r.tasks[1].lengths, (std::vector<int64_t>{100, 200, 300, 520}));
  EXPECT_EQ(r.tasks[0].success, (std::vector<uint8_t>{1, 0}));
  // Overall SR is the mean of task SRs (0.5 and 0.75), not the pooled 4/6.
  EXPECT_DOUBLE_EQ(r.success_rate, 0.625);
  // Overall AvgT pools the successful episodes: (100 + 200 + 300 + 50) / 4.
  EXPECT_DOUBLE_EQ(r.avg_t_steps, 162.5);
  EXPECT_EQ(r.trials, 6);
  EXPECT_EQ(r.successes, 4);
  EXPECT_EQ(r.control_steps, 200 + 520 + 100 + 520 + 50 + 300);
}

TEST(ScoreEpisodes, NoSuccessGivesNullAvgT) {
  EvalResult r = score_episodes({1}, {info(1, 0, false, 520), info(1, 1, false, 520)});
  EXPECT_EQ(r.success_rate, 0.0);
  EXPECT_TRUE(std::isnan(r.tasks[0].avg_t_steps));
  EXPECT_TRUE(std::isnan(r.avg_t_steps));
  nlohmann::json j = nlohmann::json::parse(r.to_json());
  EXPECT_TRUE(j.at("avg_t_steps").is_null());
  EXPECT_TRUE(j.at("tasks").at(0).at("avg_t_steps").is_null());
  EvalResult back = EvalResult::from_json(r.to_json());
  EXPECT_TRUE(std::isnan(back.avg_t_steps));
  EXPECT_NE(r.to_text().find("AvgT -"), std::string::npos) << r.to_text();
}

TEST(ScoreEpisodes, BadInput) {
  EXPECT_THROW(score_episodes({1}, {info(2, 0, true, 10)}), Error);  // task not evaluated
  EXPECT_THROW(score_episodes({1, 2}, {info(1, 0, true, 10)}), Error);  // task 2 has no episodes
  EXPECT_THROW(score_episodes({1, 1}, {info(1, 0, true, 10)}), Error);  // listed twice
  EXPECT_THROW(EvalResult::from_json("{\"success_rate\": 1}"), Error);
}

TEST(RolloutEvaluation, ExpertSucceedsOnFixedEvaluationStates) {
  RolloutEvalOptions options;
  options.task_ids = {kRolloutTask, 0};
  options.trials_per_task = 3;
  options.seed = 4;
  options.num_threads = 2;
  EvalResult r = evaluate_rollouts(options, testing_support::expert_factory());
  ASSERT_EQ(r.tasks.size(), 2u);
  EXPECT_DOUBLE_EQ(r.success_rate, 1.0);
  EXPECT_EQ(r.trials, 6);
  EXPECT_EQ(r.successes, 6);
  for (const TaskEvalResult& t : r.tasks) {
    EXPECT_EQ(t.trials, 3);
    EXPECT_EQ(t.init_states, (std::vector<int64_t>{1000, 1001, 1002}));  // disjoint from training's 0..999
    EXPECT_EQ(t.task_name, sim::make_task(t.task_id)->name());
    double sum = 0;
    for (int64_t len : t.lengths) {
      EXPECT_GT(len, 10);
      EXPECT_LT(len, sim::make_task(t.task_id)->step_limit());
      sum += static_cast<double>(len);
    }
    EXPECT_DOUBLE_EQ(t.avg_t_steps, sum / 3.0);
  }
  nlohmann::json j = nlohmann::json::parse(r.to_json());
  for (const char* key : {"success_rate", "avg_t_steps", "trials", "successes", "control_steps", "seed",
                          "first_init_state", "tasks"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  for (const char* key : {"task_id", "task_name", "trials", "successes", "success_rate", "avg_t_steps", "init_states",
                          "success", "lengths"}) {
    EXPECT_TRUE(j.at("tasks").at(0).contains(key)) << key;
  }
  EXPECT_EQ(j.at("first_init_state").get<int64_t>(), 1000);
}

TEST(RolloutEvaluation, PolicyRolloutsAreDeterministicForASeedAndThreadCount) {
  const auto& p = policies();
  RolloutEvalOptions options;
  options.task_ids = {kRolloutTask};
  options.trials_per_task = 3;
  options.seed = 11;
  options.num_threads = 1;
  auto factory = make_policy_action_source_factory(p.sft, GuidanceRule{}, "sft");
  const std::string path_a = (dir / "rollouts_a.h5").string(), path_b = (dir / "rollouts_b.h5").string(),
                    path_c = (dir / "rollouts_c.h5").string();
  EvalResult a = evaluate_rollouts(options, factory, nullptr, path_a);
  options.num_threads = 2;
  EvalResult b = evaluate_rollouts(options, factory, nullptr, path_b);
  ASSERT_EQ(a.tasks.size(), 1u);
  EXPECT_EQ(a.tasks[0].trials, 3);
  EXPECT_EQ(a.tasks[0].success.size(), 3u);
  EXPECT_EQ(a.tasks[0].success, b.tasks[0].success);
  EXPECT_EQ(a.tasks[0].lengths, b.tasks[0].lengths);
  EXPECT_EQ(a.to_json(), b.to_json());

  // The recorded actions are identical too; another seed samples other actions.
  options.seed = 12;
  evaluate_rollouts(options, factory, nullptr, path_c);
  Dataset da = load_dataset(path_a), db = load_dataset(path_b), dc = load_dataset(path_c);
  ASSERT_EQ(da.episodes.size(), 3u);
  ASSERT_EQ(dc.episodes.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(da.episodes[i].info.source, EpisodeSource::kRollout);
    EXPECT_EQ(da.episodes[i].info.init_state, 1000 + static_cast<int64_t>(i));
    EXPECT_EQ(da.episodes[i].actions.values, db.episodes[i].actions.values) << "episode " << i;
    EXPECT_NE(da.episodes[i].actions.values, dc.episodes[i].actions.values) << "episode " << i;
    EXPECT_EQ(da.episodes[i].info.success, a.tasks[0].success[i] == 1);
    EXPECT_EQ(da.episodes[i].length(), a.tasks[0].lengths[i]);
  }
}

TEST(RolloutEvaluation, GuidedPolicyRunsAndGuidanceChangesActions) {
  const auto& p = policies();
  RolloutEvalOptions options;
  options.task_ids = {kRolloutTask};
  options.trials_per_task = 2;
  options.seed = 5;
  options.num_threads = 1;
  GuidanceRule guided;
  guided.kind = GuidanceKind::kPositive;
  guided.eta = 3.0;
  const std::string path_none = (dir / "none.h5").string(), path_guided = (dir / "guided.h5").string();
  evaluate_rollouts(options, make_policy_action_source_factory(p.prcfg, GuidanceRule{}), nullptr, path_none);
  EvalResult r = evaluate_rollouts(options, make_policy_action_source_factory(p.prcfg, guided), nullptr, path_guided);
  EXPECT_EQ(r.trials, 2);
  Dataset none = load_dataset(path_none), with = load_dataset(path_guided);
  EXPECT_NE(none.episodes[0].actions.values, with.episodes[0].actions.values);
}

TEST(RolloutEvaluation, BadOptions) {
  const auto factory = testing_support::expert_factory();
  RolloutEvalOptions options;
  options.task_ids = {99};
  options.trials_per_task = 1;
  EXPECT_THROW(evaluate_rollouts(options, factory), Error);
  options.task_ids = {0};
  options.trials_per_task = 0;
  EXPECT_THROW(evaluate_rollouts(options, factory), Error);
  options.trials_per_task = 1;
  options.first_init_state = -1;
  EXPECT_THROW(evaluate_rollouts(options, factory), Error);
}

// Envs of one task for driving a PolicyActionSource by hand.
struct HandEnvs {
  std::vector<std::unique_ptr<sim::Env>> owned;
  std::vector<const sim::Env*> envs;
  explicit HandEnvs(size_t n, sim::EnvOptions options = {}) {
    auto task = sim::make_task(kRolloutTask);
    for (size_t i = 0; i < n; ++i) {
      owned.push_back(std::make_unique<sim::Env>(task, kRolloutTask, options));
      owned.back()->reset(static_cast<int64_t>(i));
      envs.push_back(owned.back().get());
    }
  }
  sim::EpisodeStart start(uint64_t seed) const {
    return {kRolloutTask, envs[0]->task().name(), envs[0]->task().instruction(), 0, seed};
  }
};

TEST(PolicyActionSource, ReplansEveryExecuteStepsOverAllSlotsThatNeedIt) {
  const auto& p = policies();
  ASSERT_EQ(p.sft->config().execute_steps, 5);
  HandEnvs h(2);
  PolicyActionSource source(p.sft, GuidanceRule{}, h.envs);
  EXPECT_EQ(source.replan_steps(), 5);
  EXPECT_EQ(source.source(), EpisodeSource::kRollout);
  std::vector<float> actions;
  const std::vector<const sim::Observation*> both = {&h.envs[0]->observation(), &h.envs[1]->observation()};

  // Both slots start together: one call for both at steps 0, 5, 10.
  source.begin_episode(0, h.start(1));
  source.begin_episode(1, h.start(2));
  std::vector<std::vector<float>> slot0_actions;
  for (int step = 0; step < 11; ++step) {
    source.act({0, 1}, both, actions);
    ASSERT_EQ(actions.size(), 2u * sim::kActionSize);
    slot0_actions.emplace_back(actions.begin(), actions.begin() + sim::kActionSize);
    EXPECT_EQ(source.policy_calls(), step / 5 + 1) << "step " << step;
  }
  EXPECT_EQ(source.chunks_sampled(), 6);
  // Within a chunk the rows are executed in turn (the observation did not change, the row did).
  EXPECT_NE(slot0_actions[0], slot0_actions[1]);
  // A new episode replans at once, whatever the previous chunk's cursor.
  source.begin_episode(1, h.start(3));
  source.act({0, 1}, both, actions);
  EXPECT_EQ(source.policy_calls(), 4);
  EXPECT_EQ(source.chunks_sampled(), 7);  // slot 1 only: slot 0 is at row 1 of its chunk
}

TEST(PolicyActionSource, StaggeredSlotsReplanOnTheirOwnSchedule) {
  const auto& p = policies();
  HandEnvs h(2);
  PolicyActionSource source(p.sft, GuidanceRule{}, h.envs);
  std::vector<float> actions;
  source.begin_episode(0, h.start(1));
  std::vector<int64_t> calls;
  for (int step = 0; step < 11; ++step) {
    if (step == 2) source.begin_episode(1, h.start(2));
    if (step < 2) {
      source.act({0}, {&h.envs[0]->observation()}, actions);
      ASSERT_EQ(actions.size(), static_cast<size_t>(sim::kActionSize));
    } else {
      source.act({0, 1}, {&h.envs[0]->observation(), &h.envs[1]->observation()}, actions);
    }
    calls.push_back(source.policy_calls());
  }
  // Slot 0 replans at steps 0, 5, 10; slot 1 (started at step 2) at steps 2 and 7.
  EXPECT_EQ(calls, (std::vector<int64_t>{1, 1, 2, 2, 2, 3, 3, 4, 4, 4, 5}));
  EXPECT_EQ(source.chunks_sampled(), 5);
}

TEST(PolicyActionSource, SameSeedsSameActions) {
  const auto& p = policies();
  HandEnvs h(1);
  auto run = [&](uint64_t seed) {
    PolicyActionSource source(p.sft, GuidanceRule{}, h.envs);
    source.begin_episode(0, h.start(seed));
    std::vector<float> all, actions;
    for (int step = 0; step < 7; ++step) {
      source.act({0}, {&h.envs[0]->observation()}, actions);
      all.insert(all.end(), actions.begin(), actions.end());
    }
    return all;
  };
  EXPECT_EQ(run(7), run(7));
  EXPECT_NE(run(7), run(8));
}

// Per-row noise: two slots of one batch in the same state with the same seed at the same
// episode step sample the same actions (a deterministic segment, continued twice, stays one);
// with batch noise they do not; the absolute step (start_step + steps taken) keys the noise.
TEST(PolicyActionSource, SharedPerRowNoiseMakesTwoContinuationsOfOneStateEqual) {
  const auto& p = policies();
  HandEnvs h(2);
  h.owned[1]->reset(0);  // both slots in init state 0
  const std::vector<const sim::Observation*> both = {&h.envs[0]->observation(), &h.envs[1]->observation()};
  auto run = [&](RolloutNoise noise, int64_t start0, int64_t start1) {
    PolicyActionSource source(p.sft, GuidanceRule{}, h.envs, "", noise);
    sim::EpisodeStart a = h.start(7), b = h.start(7);
    a.start_step = start0;
    b.start_step = start1;
    source.begin_episode(0, a);
    source.begin_episode(1, b);
    std::vector<float> actions;
    std::vector<std::vector<float>> rows(2);
    for (int step = 0; step < 6; ++step) {
      source.act({0, 1}, both, actions);
      rows[0].insert(rows[0].end(), actions.begin(), actions.begin() + sim::kActionSize);
      rows[1].insert(rows[1].end(), actions.begin() + sim::kActionSize, actions.end());
    }
    return rows;
  };
  const auto shared = run(RolloutNoise::kPerRow, 40, 40);
  EXPECT_EQ(shared[0], shared[1]);
  const auto batch = run(RolloutNoise::kBatch, 40, 40);
  EXPECT_NE(batch[0], batch[1]) << "batch noise is one draw for the whole batch: its rows differ";
  // Another absolute step draws other noise, although both slots took the same steps.
  const auto shifted = run(RolloutNoise::kPerRow, 40, 45);
  EXPECT_NE(shifted[0], shifted[1]);
  // And a slot's chunk does not depend on its partner: slot 0 alone draws what it drew beside slot 1.
  PolicyActionSource alone(p.sft, GuidanceRule{}, h.envs, "", RolloutNoise::kPerRow);
  sim::EpisodeStart a = h.start(7);
  a.start_step = 40;
  alone.begin_episode(0, a);
  std::vector<float> actions;
  alone.act({0}, {&h.envs[0]->observation()}, actions);
  ASSERT_EQ(actions.size(), static_cast<size_t>(sim::kActionSize));
  for (int i = 0; i < sim::kActionSize; ++i) EXPECT_NEAR(actions[i], shared[0][i], 1e-5) << i;
}

TEST(PolicyActionSource, RefusesUntrainedGuidanceAndMissingObservations) {
  const auto& p = policies();
  HandEnvs h(1);
  GuidanceRule facd;
  facd.kind = GuidanceKind::kFacd;
  GuidanceRule positive;
  positive.kind = GuidanceKind::kPositive;
  EXPECT_THROW(make_policy_action_source_factory(p.sft, facd, "sft.pt"), Error);
  EXPECT_THROW(make_policy_action_source_factory(p.sft, positive, "sft.pt"), Error);
  EXPECT_THROW(make_policy_action_source_factory(p.prcfg, facd, "prcfg.pt"), Error);
  EXPECT_NO_THROW(make_policy_action_source_factory(p.prcfg, positive, "prcfg.pt"));
  try {
    make_policy_action_source_factory(p.prcfg, facd, "prcfg.pt");
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("prcfg.pt"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("facd"), std::string::npos) << e.what();
  }
  auto image_policy = std::make_shared<const Policy>(testing_support::train_image_policy());
  try {
    PolicyActionSource source(image_policy, GuidanceRule{}, h.envs, "images.pt");
    ADD_FAILURE() << "an image policy ran on state-only envs";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("--obs rgb"), std::string::npos) << e.what();
  }
  // With images rendered at the policy's size the layout fits.
  sim::EnvOptions rgb = env_options_from_text("auto", 0, image_policy.get());
  EXPECT_TRUE(rgb.agentview_rgb);
  EXPECT_FALSE(rgb.state);
  EXPECT_EQ(rgb.image_size, 16);
  EXPECT_NO_THROW(check_policy_runs_on(*image_policy, rgb));
  rgb.image_size = 32;
  EXPECT_THROW(check_policy_runs_on(*image_policy, rgb), Error);
  EXPECT_THROW(env_options_from_text("depth", 0, nullptr), Error);
}

}  // namespace
}  // namespace pace::eval

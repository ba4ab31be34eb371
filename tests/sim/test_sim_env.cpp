// Env, VecEnv and predicates: bad input, determinism, hand-built states, observations.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "core/error.h"
#include "sim/vec_env.h"
#include "sim_test_util.h"

namespace pace::sim {
namespace {

// Task ids used below (see sim/tasks/tasks.cpp).
constexpr int64_t kBasketTask = 0, kDrawerTask = 2, kStoveTask = 3;

TEST(SimRegistry, TenTasksWithThreeToFivePhases) {
  auto tasks = make_tasks();
  ASSERT_EQ(tasks.size(), 10u);
  for (const auto& t : tasks) {
    EXPECT_GE(t->num_phases(), 3) << t->name();
    EXPECT_LE(t->num_phases(), 5) << t->name();
    EXPECT_FALSE(t->instruction().empty());
  }
}

TEST(SimRegistry, UnknownTaskIsAnError) {
  EXPECT_THROW(make_task(10), Error);
  EXPECT_THROW(make_task(-1), Error);
  EXPECT_THROW(parse_task_list("0,99"), Error);
  EXPECT_THROW(parse_task_list("no_such_task"), Error);
  EXPECT_THROW(parse_task_list("1,,2"), Error);
  EXPECT_EQ(parse_task_list("all").size(), 10u);
  EXPECT_EQ(parse_task_list("stove_pot,1"), (std::vector<int64_t>{3, 1}));
}

TEST(SimEnv, BadActionsAreErrors) {
  Env env(make_task(kBasketTask), kBasketTask);
  std::vector<float> short_action(6, 0.0f);
  EXPECT_THROW(env.step(short_action), Error);
  std::vector<float> nan_action(7, 0.0f);
  nan_action[2] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(env.step(nan_action), Error);
  nan_action[2] = std::numeric_limits<float>::infinity();
  EXPECT_THROW(env.step(nan_action), Error);
  EXPECT_EQ(env.steps(), 0);
  EXPECT_THROW(env.reset(-1), Error);
}

TEST(SimEnv, ObservationsHaveFixedWidthAndNoImagesByDefault) {
  Env env(make_task(kDrawerTask), kDrawerTask);
  const Observation& o = env.observation();
  EXPECT_EQ(o.state.size(), static_cast<size_t>(kStateSize));
  EXPECT_EQ(o.proprio.size(), static_cast<size_t>(kProprioSize));
  EXPECT_TRUE(o.agentview_rgb.empty());
  EXPECT_NEAR(o.proprio[7], 2 * geom::kFingerOpen_m, 1e-3);  // open fingers
  for (int i = 0; i < 8; ++i) EXPECT_EQ(o.state[static_cast<size_t>(i)], o.proprio[static_cast<size_t>(i)]);
}

TEST(SimEnv, InitialStatesAreIndexedAndDistinct) {
  Env env(make_task(kBasketTask), kBasketTask);
  env.reset(3);
  auto a = env.observation().state;
  env.reset(4);
  auto b = env.observation().state;
  env.reset(3);
  EXPECT_EQ(env.observation().state, a);
  EXPECT_NE(a, b);
}

TEST(SimEnv, SameInitAndActionsGiveBitwiseSameTrajectory) {
  auto task = make_task(kStoveTask);
  Env first(task, kStoveTask), second(task, kStoveTask);
  auto run = [](Env& env, uint64_t seed) {
    env.reset(5);
    ExpertSettings settings;
    settings.noise = 0.5;
    auto expert = env.task().make_expert(settings, seed);
    std::vector<float> trace;
    for (int t = 0; t < 120 && !env.done(); ++t) {
      env.step(expert->act(env.world(), env.phase()));
      const auto& s = env.observation().state;
      trace.insert(trace.end(), s.begin(), s.end());
    }
    return trace;
  };
  auto a = run(first, 7);
  auto b = run(second, 7);
  auto c = run(first, 7);  // the same Env again, after a reset
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(0, std::memcmp(a.data(), b.data(), a.size() * sizeof(float)));
  ASSERT_EQ(a.size(), c.size());
  EXPECT_EQ(0, std::memcmp(a.data(), c.data(), a.size() * sizeof(float)));
  EXPECT_NE(run(second, 8), a);  // another noise seed, another trajectory
}

// A snapshot loaded into another Env continues bitwise as the Env it was taken from and as a
// replay of the same frame (mjData's warm starts included): the episode runner starts
// continuations of one frame from one replay's copy. Another task's snapshot is refused.
TEST(SimEnv, ALoadedSnapshotContinuesBitwiseAsTheReplayWould) {
  auto task = make_task(kStoveTask);
  Env recorder(task, kStoveTask);
  ExpertSettings noisy;
  noisy.noise = 0.5;
  recorder.reset(5);
  auto expert = recorder.task().make_expert(noisy, 7);
  std::vector<float> actions;
  while (!recorder.done() && recorder.steps() < 200) {
    std::vector<float> a = expert->act(recorder.world(), recorder.phase());
    actions.insert(actions.end(), a.begin(), a.end());
    recorder.step(a);
  }
  const int64_t t = 25, k = 40;
  ASSERT_GE(static_cast<int64_t>(actions.size()) / kActionSize, t + k);
  Env replayed(task, kStoveTask), copied(task, kStoveTask);
  replayed.restore(5, actions.data(), t);
  EnvSnapshot snapshot;
  replayed.save(snapshot);
  copied.reset(9);  // elsewhere first: load must overwrite everything
  copied.step(std::vector<float>(kActionSize, 0.3f));
  copied.load(snapshot);
  EXPECT_EQ(copied.steps(), t);
  EXPECT_EQ(copied.phase(), replayed.phase());
  EXPECT_EQ(copied.init_state(), 5);
  EXPECT_EQ(copied.observation().state, replayed.observation().state);
  for (int64_t i = t; i < t + k; ++i) {
    replayed.step(actions.data() + i * kActionSize, kActionSize);
    copied.step(actions.data() + i * kActionSize, kActionSize);
    ASSERT_EQ(0, std::memcmp(replayed.observation().state.data(), copied.observation().state.data(),
                             replayed.observation().state.size() * sizeof(float)))
        << "step " << i;
    ASSERT_EQ(copied.phase(), replayed.phase());
  }
  Env other(make_task(kDrawerTask), kDrawerTask);
  EXPECT_THROW(other.load(snapshot), Error);
  EXPECT_THROW(other.load(EnvSnapshot{}), Error);
}

TEST(SimVecEnv, MatchesSingleEnvsForAnyThreadCount) {
  auto task = make_task(kBasketTask);
  auto rollout = [&](size_t threads) {
    std::vector<std::unique_ptr<Env>> envs;
    for (int i = 0; i < 3; ++i) envs.push_back(std::make_unique<Env>(task, kBasketTask));
    VecEnv vec(std::move(envs), threads);
    vec.reset({0, 1, 2}, {0, 1, 2});
    std::vector<std::unique_ptr<Expert>> experts;
    for (int i = 0; i < 3; ++i) experts.push_back(task->make_expert({}, 1));
    std::vector<float> actions(3 * kActionSize);
    std::vector<StepResult> results;
    for (int t = 0; t < 40; ++t) {
      for (size_t i = 0; i < 3; ++i) {
        auto a = experts[i]->act(vec.env(i).world(), vec.env(i).phase());
        std::copy(a.begin(), a.end(), actions.begin() + static_cast<long>(i * kActionSize));
      }
      vec.step(actions, {true, true, true}, results);
    }
    std::vector<float> out;
    for (size_t i = 0; i < 3; ++i) {
      const auto& s = vec.env(i).observation().state;
      out.insert(out.end(), s.begin(), s.end());
    }
    return out;
  };
  EXPECT_EQ(rollout(1), rollout(2));
  std::vector<std::unique_ptr<Env>> envs;
  envs.push_back(std::make_unique<Env>(task, kBasketTask));
  VecEnv vec(std::move(envs), 1);
  std::vector<StepResult> results;
  EXPECT_THROW(vec.step(std::vector<float>(6, 0.0f), {true}, results), Error);
}

// Hand-built states: move objects and joints, then ask the predicates.
TEST(SimPredicates, BlockInBasketOrNot) {
  Env env(make_task(kBasketTask), kBasketTask);
  World& w = env.mutable_world();
  const int red = 0, blue = 1, basket = 2;
  const Vec3 b = w.pos(basket);
  EXPECT_FALSE(w.in_basket(red, basket));
  w.place_movable(red, {b[0], b[1], geom::kBasketFloorTop + geom::kBlockHalf}, 0.0);
  w.place_movable(blue, {b[0] + 0.2, b[1], geom::kBlockHalf}, 0.0);
  mj_forward(env.model(), env.data());
  EXPECT_TRUE(w.in_basket(red, basket));
  EXPECT_FALSE(w.in_basket(blue, basket));
  // Above the basket (held high) is not in it.
  w.place_movable(red, {b[0], b[1], 0.2}, 0.0);
  mj_forward(env.model(), env.data());
  EXPECT_FALSE(w.in_basket(red, basket));
  // Both in: the task's success predicate holds and the phase is the last.
  w.place_movable(red, {b[0] - 0.03, b[1], geom::kBasketFloorTop + geom::kBlockHalf}, 0.0);
  w.place_movable(blue, {b[0] + 0.03, b[1], geom::kBasketFloorTop + geom::kBlockHalf}, 0.0);
  mj_forward(env.model(), env.data());
  env.refresh();
  EXPECT_TRUE(env.success());
  EXPECT_EQ(env.phase(), 3);
}

TEST(SimPredicates, DrawerOpenOrClosed) {
  Env env(make_task(kDrawerTask), kDrawerTask);
  World& w = env.mutable_world();
  const int cabinet = 0;
  EXPECT_TRUE(w.drawer_closed(cabinet));
  EXPECT_FALSE(w.drawer_open(cabinet));
  EXPECT_EQ(env.phase(), 0);
  w.set_drawer_opening(cabinet, 0.14);
  mj_forward(env.model(), env.data());
  env.refresh();
  EXPECT_TRUE(w.drawer_open(cabinet));
  EXPECT_FALSE(w.drawer_closed(cabinet));
  EXPECT_EQ(env.phase(), 1);  // on to grasping the block
  EXPECT_NEAR(env.observation().state[kStateSize - 2], 0.14, 1e-6);
  w.set_drawer_opening(cabinet, 0.06);
  mj_forward(env.model(), env.data());
  EXPECT_FALSE(w.drawer_open(cabinet));
  EXPECT_FALSE(w.drawer_closed(cabinet));
}

TEST(SimPredicates, KnobOnOrOff) {
  Env env(make_task(kStoveTask), kStoveTask);
  World& w = env.mutable_world();
  const int stove = 0;
  EXPECT_FALSE(w.knob_on(stove));
  EXPECT_EQ(env.phase(), 0);
  w.set_knob_angle(stove, 1.3);
  mj_forward(env.model(), env.data());
  env.refresh();
  EXPECT_TRUE(w.knob_on(stove));
  EXPECT_EQ(env.phase(), 1);
  EXPECT_NEAR(env.observation().state[kStateSize - 1], 1.3, 1e-6);
  EXPECT_FALSE(env.success());  // the pot is not on the burner yet
}

TEST(SimPredicates, ProgressEstimateIsInUnitRangeAndRisesTowardTheGoal) {
  Env env(make_task(kStoveTask), kStoveTask);
  World& w = env.mutable_world();
  const float off = env.phase_progress();
  w.set_knob_angle(0, 0.5);
  mj_forward(env.model(), env.data());
  env.refresh();
  EXPECT_GE(off, 0.0f);
  EXPECT_GT(env.phase_progress(), off);
  EXPECT_LE(env.phase_progress(), 1.0f);
}

}  // namespace
}  // namespace pace::sim

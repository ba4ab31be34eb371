// The noiseless expert of every task succeeds on fixed initial states, and its phases
// advance in order. PACE_SIM_EXPERT_STATES=50 measures the rate over 50 states.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>

#include "sim_test_util.h"

namespace pace::sim {
namespace {

int64_t states_to_check() {
  const char* env = std::getenv("PACE_SIM_EXPERT_STATES");
  return env ? std::atoll(env) : 4;
}

class ExpertTest : public ::testing::TestWithParam<int64_t> {};

TEST_P(ExpertTest, NoiselessExpertSucceedsWithPhasesInOrder) {
  const int64_t task_id = GetParam();
  Env env(make_task(task_id), task_id);
  const int64_t n = states_to_check();
  int64_t successes = 0;
  for (int64_t i = 0; i < n; ++i) {
    auto run = testing::run_expert(env, i);
    successes += run.success ? 1 : 0;
    if (std::getenv("PACE_SIM_VERBOSE")) {
      std::printf("task %lld state %lld: %s in %lld steps, final phase %d\n", static_cast<long long>(task_id),
                  static_cast<long long>(i), run.success ? "success" : "FAIL", static_cast<long long>(run.steps),
                  run.phases.back());
    }
    if (!run.success) continue;
    for (size_t t = 1; t < run.phases.size(); ++t) {
      ASSERT_GE(run.phases[t], run.phases[t - 1]) << "phase went back at step " << t << ", init state " << i;
    }
    EXPECT_EQ(run.phases.front(), 0);
    EXPECT_EQ(run.phases.back(), env.task().num_phases() - 1);
  }
  std::printf("task %lld (%s): noiseless expert %lld/%lld\n", static_cast<long long>(task_id),
              env.task().name().c_str(), static_cast<long long>(successes), static_cast<long long>(n));
  // At least 95% (all of the default 4 fixed states).
  EXPECT_GE(successes * 100, 95 * n);
}

INSTANTIATE_TEST_SUITE_P(AllTasks, ExpertTest, ::testing::Range<int64_t>(0, 10));

}  // namespace
}  // namespace pace::sim

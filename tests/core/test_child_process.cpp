#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <thread>
#include <vector>

#include "core/child_process.h"

namespace pace {
namespace {

using Status = ChildOutcome::Status;

TEST(ChildProcess, FinishedWork) {
  ChildOutcome outcome = run_in_child([] {});
  EXPECT_EQ(outcome.status, Status::kOk);
}

TEST(ChildProcess, PassesBackAPaceErrorWithItsContext) {
  ChildOutcome outcome = run_in_child([] { throw Error("bad thing", {"f.h5", "demo_3", "actions"}); });
  ASSERT_EQ(outcome.status, Status::kError);
  EXPECT_EQ(outcome.message, "bad thing");
  EXPECT_EQ(outcome.context.file, "f.h5");
  EXPECT_EQ(outcome.context.episode, "demo_3");
  EXPECT_EQ(outcome.context.key, "actions");
}

TEST(ChildProcess, ContainsASegfault) {
  ChildOutcome outcome = run_in_child([] { std::raise(SIGSEGV); });
  ASSERT_EQ(outcome.status, Status::kCrashed);
  EXPECT_EQ(outcome.signal, SIGSEGV);
}

TEST(ChildProcess, AnExitWithoutAReportIsACrash) {
  // What a library that calls exit(1) itself looks like: not a pace::Error, not success.
  ChildOutcome outcome = run_in_child([] { ::_exit(1); });
  EXPECT_EQ(outcome.status, Status::kCrashed);
  EXPECT_EQ(outcome.signal, 0);
}

TEST(ChildProcess, KillsWorkThatRunsOutOfTime) {
  ChildLimits limits;
  limits.timeout_s = 0.3;
  const auto start = std::chrono::steady_clock::now();
  ChildOutcome outcome = run_in_child([] { std::this_thread::sleep_for(std::chrono::seconds(30)); }, limits);
  const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  EXPECT_EQ(outcome.status, Status::kTimedOut);
  EXPECT_LT(waited, 5.0);
}

TEST(ChildProcess, ARunawayAllocationFailsInsteadOfTakingTheMachine) {
  ChildLimits limits;
  limits.extra_address_space_bytes = int64_t{256} << 20;
  ChildOutcome outcome = run_in_child(
      [] {
        std::vector<char> huge(size_t{8} << 30);
        huge[12345] = 1;
      },
      limits);
  ASSERT_EQ(outcome.status, Status::kError);
  EXPECT_EQ(outcome.message, "ran out of memory");
}

TEST(ChildProcess, TheParentKeepsWorkingAfterwards) {
  int calls = 0;
  for (int i = 0; i < 20; ++i) {
    ChildOutcome outcome = run_in_child([] {});
    calls += outcome.status == Status::kOk;
  }
  EXPECT_EQ(calls, 20);
}

}  // namespace
}  // namespace pace

// `pace loop` across ranks as real processes on one machine: two ranks give the main table of
// one process (the sharded collections are the same episodes, training differs by float
// summation order only), a two-rank run killed after round 0 resumes to the table of an
// uninterrupted one without redoing round 0, and a rank killed mid-loop makes the other exit
// in time, naming it, with the run unfinished.
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "data/episode_store.h"
#include "support/rank_processes.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::free_port;
using testing_support::read_file;
using testing_support::run_command;
using testing_support::wait_for;
using Clock = std::chrono::steady_clock;
const fs::path dir = testing_support::scratch_dir("dist_loop");
const std::string pace_bin = PACE_BINARY;

// configs/quick.toml cut to what the assertions need: its two tasks, one seed, one round, the
// sft and pace methods (pretraining, the visual encoder, a critic, labels, the router and a
// distillation), a few episodes each and a few dozen steps. One collection thread per rank:
// two ranks use the two cores.
const char* kTinyLoop = R"(
[run]
rounds = 1
seeds = [0]
methods = ["sft", "pace"]
distill_steps = 20
threads = 1
collect_threads = 1
[sim]
tasks = "0,3"
demos_per_task = 2
rollouts_per_task = 2
valid_demos_per_task = 1
[pretrain]
tasks = "0,3"
episodes_per_task = 2
first_state = 3000
steps = 30
[observations]
image_size = 16
[features]
episodes_per_task = 1
feature_dim = 8
channels = 4
steps = 10
[critic]
stage1_epochs = 2
stage2_epochs = 1
window_radius = 4
temporal_layers = 1
frame_dim = 16
motion_dim = 16
hidden_dim = 16
base_hidden = 16
correction_hidden = 16
[credit]
horizon = 10
[policy]
steps = 20
batch_size = 32
hidden = [32]
flow_steps = 2
[eval]
states_per_task = 2
)";

std::string config_path() { return (dir / "tiny.toml").string(); }

std::string loop_args(const fs::path& run, bool resume = false) {
  return "--log-level warn loop --config " + config_path() + " --out " + run.string() + (resume ? " --resume" : "");
}

std::string launch(int nproc, const std::string& args, double timeout_s = 60.0) {
  std::ostringstream t;
  t << timeout_s;
  return "launch --nproc " + std::to_string(nproc) + " --timeout " + t.str() + " --master-port " +
         std::to_string(free_port()) + " -- " + args;
}

// The main table of `pace loop`'s output: its rows, each split into its five columns.
std::vector<std::vector<std::string>> table_rows(const std::string& output) {
  std::vector<std::vector<std::string>> rows;
  std::stringstream lines(output.substr(std::min(output.size(), output.find("Method "))));
  std::string line;
  std::getline(lines, line);  // header
  std::getline(lines, line);  // rule
  while (std::getline(lines, line) && line.rfind("wall time", 0) != 0 && !line.empty()) {
    std::vector<std::string> cells;
    for (size_t at = 0; at < line.size(); at += 19) {
      std::string cell = line.substr(at, 18);
      cell.erase(cell.find_last_not_of(' ') + 1);
      cells.push_back(cell);
    }
    rows.push_back(cells);
  }
  return rows;
}

// The episodes of a store as (name, task, init state, success, length), in order.
std::vector<std::string> listing(const fs::path& store) {
  std::vector<std::string> out;
  EpisodeReader reader(store.string());
  for (const auto& e : reader.episodes()) {
    out.push_back(e.name + " task " + std::to_string(e.task_id) + " state " + std::to_string(e.init_state) +
                  (e.success ? " success " : " failure ") + std::to_string(e.num_samples));
  }
  return out;
}

class DistLoop : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::ofstream(config_path()) << kTinyLoop;
    one_ = run_command(pace_bin + " " + loop_args(dir / "one"));
    two_ = run_command(pace_bin + " " + launch(2, loop_args(dir / "two")));
  }
  static void TearDownTestSuite() { fs::remove_all(dir); }
  static testing_support::CommandResult one_, two_;
};
testing_support::CommandResult DistLoop::one_, DistLoop::two_;

TEST_F(DistLoop, TwoRanksGiveTheTableOfOneProcess) {
  ASSERT_EQ(one_.exit_code, 0) << one_.output;
  ASSERT_EQ(two_.exit_code, 0) << two_.output;
  // Collections sharded by task are the one-process episodes; the expert's exactly.
  for (const char* store : {"shared/pretrain/corpus.h5", "shared/pretrain/encoder_corpus.h5",
                            "shared/seed_0/round_0/demos.h5", "shared/seed_0/round_0/valid.h5"}) {
    EXPECT_EQ(listing(dir / "two" / store), listing(dir / "one" / store)) << store;
  }
  // The policies' collections: the same trials with the same outcomes and lengths.
  for (const char* store : {"shared/seed_0/round_0/eval_rollouts.h5", "pace/seed_0/round_1/rollouts.h5"}) {
    EXPECT_EQ(listing(dir / "two" / store), listing(dir / "one" / store)) << store;
  }
  const auto one = table_rows(one_.output), two = table_rows(two_.output);
  ASSERT_EQ(one.size(), 2u) << one_.output;
  ASSERT_EQ(two.size(), one.size()) << two_.output;
  for (size_t r = 0; r < one.size(); ++r) {
    ASSERT_EQ(two[r].size(), 5u) << two_.output;
    // Method, SR and AvgT: the same trials succeed in the same number of steps (the policies
    // differ by float summation order, too little to flip an outcome here).
    for (size_t c = 0; c < 3; ++c) EXPECT_EQ(two[r][c], one[r][c]) << "row " << r << " column " << c;
    // The critic's MAEs (return units, 2 decimals) up to float summation order in training.
    for (size_t c = 3; c < 5; ++c) {
      if (one[r][c] == "-" || two[r][c] == "-") {
        EXPECT_EQ(two[r][c], one[r][c]) << "row " << r << " column " << c;
        continue;
      }
      // The episodes the SFT policy recorded differ by that order's rounding too: ~1e-4 of the
      // MAE measured; 0.5% leaves room and still catches a critic trained on other data.
      const double expected = std::stod(one[r][c]);
      EXPECT_NEAR(std::stod(two[r][c]), expected, 5e-3 * std::abs(expected) + 0.01) << "row " << r << " column " << c;
    }
  }
  // Only rank 0 wrote: no shard is left, and one log.
  for (const auto& entry : fs::recursive_directory_iterator(dir / "two")) {
    EXPECT_EQ(entry.path().string().find(".rank"), std::string::npos) << entry.path();
    EXPECT_EQ(entry.path().string().find(".tmp."), std::string::npos) << entry.path();
    EXPECT_EQ(entry.path().string().find(".frames.h5"), std::string::npos) << entry.path();
  }
  EXPECT_TRUE(fs::exists(dir / "two" / "report.md"));
}

TEST_F(DistLoop, ATwoRankRunKilledAfterRoundZeroResumesToTheSameTable) {
  ASSERT_EQ(two_.exit_code, 0) << two_.output;
  const fs::path run = dir / "killed";
  const fs::path round0 = run / "shared" / "seed_0" / "round_0";
  const pid_t launcher = testing_support::spawn(pace_bin, {{"OMP_NUM_THREADS", "1"}}, launch(2, loop_args(run)),
                                                (dir / "killed.log").string());
  const auto start = Clock::now();
  while (!fs::exists(round0 / "eval.json") && std::chrono::duration<double>(Clock::now() - start).count() < 300.0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  testing_support::kill_launched_rank(launcher, -1);
  EXPECT_NE(wait_for(launcher, 60.0), 0);
  ASSERT_TRUE(fs::exists(round0 / "eval.json")) << read_file((dir / "killed.log").string());
  ASSERT_FALSE(fs::exists(run / "loop_done.json"));
  ASSERT_FALSE(fs::exists(run / "pace" / "seed_0" / "round_1" / "policy.pt"));
  const auto policy_time = fs::last_write_time(round0 / "policy.pt");
  const std::string eval_json = read_file((round0 / "eval.json").string());

  auto resumed = run_command(pace_bin + " " + launch(2, loop_args(run, /*resume=*/true)));
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_EQ(table_rows(resumed.output), table_rows(two_.output)) << resumed.output;
  // Round 0 was done: kept, not redone.
  EXPECT_EQ(fs::last_write_time(round0 / "policy.pt"), policy_time);
  EXPECT_EQ(read_file((round0 / "eval.json").string()), eval_json);
  EXPECT_TRUE(fs::exists(run / "loop_done.json"));
}

TEST_F(DistLoop, ARankKilledMidLoopStopsTheOtherWithinTheTimeout) {
  const fs::path run = dir / "rank_killed";
  const double timeout_s = 5.0;
  const std::string log = (dir / "rank_killed.log").string();
  const pid_t launcher =
      testing_support::spawn(pace_bin, {{"OMP_NUM_THREADS", "1"}}, launch(2, loop_args(run), timeout_s), log);
  // Mid-loop: once the pretraining corpus is merged, the ranks train together.
  const auto start = Clock::now();
  while (!fs::exists(run / "shared" / "pretrain" / "corpus.h5") &&
         std::chrono::duration<double>(Clock::now() - start).count() < 120.0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_TRUE(fs::exists(run / "shared" / "pretrain" / "corpus.h5")) << read_file(log);
  testing_support::kill_launched_rank(launcher, 1);
  double elapsed_s = 0.0;
  const int code = wait_for(launcher, 60.0, &elapsed_s);
  const std::string output = read_file(log);
  EXPECT_NE(code, 0) << output;
  EXPECT_NE(code, -1) << "the launch did not end by itself: " << output;
  // Rank 0 finishes what it is doing alone at most (a few seconds here), then waits out the timeout.
  EXPECT_LT(elapsed_s, timeout_s + 10.0) << output;
  EXPECT_NE(output.find("pace launch: rank 1 was killed by signal 9"), std::string::npos) << output;
  EXPECT_NE(output.find("pace: error: rank 1 stopped answering"), std::string::npos) << output;
  EXPECT_FALSE(fs::exists(run / "loop_done.json"));
}

}  // namespace
}  // namespace pace

// `pace study` end to end on a tiny config: its statistics against values computed here from
// its own per-seed development results (the exact tests by enumeration), a study killed after
// its first seed and resumed, two ranks against one, and the refusals of bad input.
// One 2-seed study is shared by the cases (SetUpTestSuite); the others compare against it.
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "support/rank_processes.h"
#include "support/run_command.h"

namespace fs = std::filesystem;
using nlohmann::json;
using pace::testing_support::CommandResult;
using pace::testing_support::read_file;
using pace::testing_support::run_command;

namespace {

const std::string kPace = PACE_BINARY;

// configs/quick.toml cut further: one task, one round, a few dozen optimiser steps; the
// numbers say that the study runs, not how well any method works.
const char* kTinyConfig = R"([run]
rounds = 1
seeds = [0, 1]
methods = ["sft", "filtered-bc", "recap"]
distill_steps = 20
threads = 1
collect_threads = 1

[sim]
tasks = "0"
demos_per_task = 2
rollouts_per_task = 2
valid_demos_per_task = 1

[pretrain]
tasks = "0"
episodes_per_task = 2
steps = 20

[observations]
critic = ["features", "proprio"]
policy = ["state", "proprio"]
image_size = 16

[features]
episodes_per_task = 1
feature_dim = 8
channels = 4
steps = 10

[critic]
stage1_epochs = 2
stage2_epochs = 1
patience = 1
window_radius = 2
temporal_layers = 1
frame_dim = 16
motion_dim = 16
hidden_dim = 16
base_hidden = 32
correction_hidden = 16

[policy]
steps = 30
batch_size = 64
hidden = [32, 32]
flow_steps = 2

[eval]
every_round = false
states_per_task = 2

[study]
states_per_task = 2
first_state = 3000
)";

class TinyStudy : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pace_study_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    config_ = (dir_ / "tiny.toml").string();
    std::ofstream(config_) << kTinyConfig;
    first_ = new CommandResult(run_command(study_command(dir_ / "one", "")));
  }
  static void TearDownTestSuite() {
    fs::remove_all(dir_);
    delete first_;
    first_ = nullptr;
  }
  void SetUp() override { ASSERT_EQ(first_->exit_code, 0) << first_->output; }

  static std::string study_args(const fs::path& out, const std::string& extra) {
    return "--log-level warn study --config " + config_ + " --seeds 0-1 --out " + out.string() + " " + extra;
  }
  static std::string study_command(const fs::path& out, const std::string& extra) {
    return kPace + " " + study_args(out, extra);
  }

  static fs::path dir_;
  static std::string config_;
  static CommandResult* first_;
};
fs::path TinyStudy::dir_;
std::string TinyStudy::config_;
CommandResult* TinyStudy::first_ = nullptr;

double mean_of(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

double se_of(const std::vector<double>& v) {
  const double m = mean_of(v);
  double ss = 0.0;
  for (double x : v) ss += (x - m) * (x - m);
  return std::sqrt(ss / static_cast<double>(v.size() - 1)) / std::sqrt(static_cast<double>(v.size()));
}

// Every statistic of study.json recomputed from the per-seed development files alone.
TEST_F(TinyStudy, StatisticsEqualAnIndependentComputationFromThePerSeedResults) {
  const fs::path run = dir_ / "one";
  const json study = json::parse(read_file((run / "study.json").string()));
  const std::vector<std::string> methods = {"sft", "filtered-bc", "recap"};
  const std::vector<int64_t> seeds = {0, 1};
  EXPECT_EQ(study.at("seeds").get<std::vector<int64_t>>(), seeds);
  EXPECT_EQ(study.at("seeds_requested").get<int64_t>(), 2);
  // successes[m][s] from RUN/seed_<s>/development/<m>.json, counted from its per-trial outcomes.
  std::vector<std::vector<int64_t>> successes(methods.size());
  int64_t trials = 0;
  for (size_t m = 0; m < methods.size(); ++m) {
    for (int64_t s : seeds) {
      const json e =
          json::parse(read_file((run / ("seed_" + std::to_string(s)) / "development" / (methods[m] + ".json")).string()));
      int64_t wins = 0, n = 0;
      for (const json& task : e.at("tasks")) {
        EXPECT_EQ(task.at("init_states").front().get<int64_t>(), 3000);  // [study] first_state
        for (const json& outcome : task.at("success")) {
          wins += outcome.get<int64_t>();
          ++n;
        }
      }
      EXPECT_EQ(n, 2);  // one task, [study] states_per_task = 2
      trials = n;
      successes[m].push_back(wins);
    }
  }
  const json& jm = study.at("methods");
  ASSERT_EQ(jm.size(), methods.size());
  for (size_t m = 0; m < methods.size(); ++m) {
    EXPECT_EQ(jm[m].at("method"), methods[m]);
    EXPECT_EQ(jm[m].at("successes").get<std::vector<int64_t>>(), successes[m]);
    std::vector<double> rates;
    for (int64_t w : successes[m]) rates.push_back(static_cast<double>(w) / trials);
    EXPECT_NEAR(jm[m].at("success_rate_mean").get<double>(), mean_of(rates), 1e-12);
    EXPECT_NEAR(jm[m].at("success_rate_se").get<double>(), se_of(rates), 1e-12);
  }
  // Default pairs: every method against the first. Exact tests by enumeration of all 2^n sign
  // vectors; Holm over the two pairs by its definition.
  const json& jp = study.at("pairs");
  ASSERT_EQ(jp.size(), 2u);
  std::vector<double> sign_p, flip_p;
  for (size_t i = 0; i < 2; ++i) {
    const size_t a = i + 1, b = 0;
    EXPECT_EQ(jp[i].at("a"), methods[a]);
    EXPECT_EQ(jp[i].at("b"), methods[b]);
    std::vector<int64_t> d;
    std::vector<double> diff;
    for (size_t s = 0; s < seeds.size(); ++s) {
      d.push_back(successes[a][s] - successes[b][s]);
      diff.push_back(static_cast<double>(d.back()) / trials);
    }
    const std::vector<double> stored = jp[i].at("differences").get<std::vector<double>>();
    ASSERT_EQ(stored.size(), diff.size());
    for (size_t s = 0; s < diff.size(); ++s) EXPECT_NEAR(stored[s], diff[s], 1e-12);
    EXPECT_NEAR(jp[i].at("mean").get<double>(), mean_of(diff), 1e-12);
    EXPECT_NEAR(jp[i].at("se").get<double>(), se_of(diff), 1e-12);
    int64_t pos = 0, neg = 0, ties = 0;
    for (int64_t x : d) (x > 0 ? pos : x < 0 ? neg : ties) += 1;
    const json& st = jp[i].at("sign_test");
    EXPECT_EQ(st.at("positive").get<int64_t>(), pos);
    EXPECT_EQ(st.at("negative").get<int64_t>(), neg);
    EXPECT_EQ(st.at("ties_dropped").get<int64_t>(), ties);
    const int64_t n = pos + neg;
    int64_t extreme_sign = 0;
    for (int64_t mask = 0; mask < (int64_t{1} << n); ++mask) {
      const int64_t ones = __builtin_popcountll(static_cast<uint64_t>(mask));
      if (std::min(ones, n - ones) <= std::min(pos, neg)) ++extreme_sign;
    }
    const double expect_sign = n == 0 ? 1.0 : static_cast<double>(extreme_sign) / static_cast<double>(1 << n);
    EXPECT_NEAR(st.at("p").get<double>(), expect_sign, 1e-12);
    int64_t observed = 0, extreme_flip = 0;
    for (int64_t x : d) observed += x;
    const int64_t k = static_cast<int64_t>(d.size());
    for (int64_t mask = 0; mask < (int64_t{1} << k); ++mask) {
      int64_t sum = 0;
      for (int64_t s = 0; s < k; ++s) sum += ((mask >> s) & 1 ? -1 : 1) * d[static_cast<size_t>(s)];
      if (std::llabs(sum) >= std::llabs(observed)) ++extreme_flip;
    }
    EXPECT_NEAR(jp[i].at("sign_flip").at("p").get<double>(), static_cast<double>(extreme_flip) / (1 << k), 1e-12);
    sign_p.push_back(expect_sign);
    flip_p.push_back(static_cast<double>(extreme_flip) / (1 << k));
  }
  // Holm for two: the smaller p times 2, the larger p at least that, both capped at 1.
  for (const auto& [family, key] : {std::pair{sign_p, "sign_test"}, std::pair{flip_p, "sign_flip"}}) {
    const size_t lo = family[0] <= family[1] ? 0 : 1, hi = 1 - lo;
    const double adj_lo = std::min(1.0, 2.0 * family[lo]);
    const double adj_hi = std::max(adj_lo, std::min(1.0, family[hi]));
    EXPECT_NEAR(jp[lo].at(key).at("p_holm").get<double>(), adj_lo, 1e-12) << key;
    EXPECT_NEAR(jp[hi].at(key).at("p_holm").get<double>(), adj_hi, 1e-12) << key;
  }
  // No timings in study.json (so studies compare byte for byte); the seeds' own files keep them.
  EXPECT_EQ(read_file((run / "study.json").string()).find("_s\""), std::string::npos);
  EXPECT_TRUE(json::parse(read_file((run / "seed_0" / "seed_done.json").string())).contains("loop_s"));
}

TEST_F(TinyStudy, WritesTheReportAndEachSeedIsALoopRunFolder) {
  const fs::path run = dir_ / "one";
  const std::string md = read_file((run / "report.md").string());
  EXPECT_NE(md.find("ties dropped"), std::string::npos);
  EXPECT_NE(md.find("Filtered BC - SFT"), std::string::npos);
  EXPECT_NE(md.find("ReCAP - SFT"), std::string::npos);
  EXPECT_NE(first_->output.find("wrote "), std::string::npos);
  // The seeds share one pretraining: the seed folders hold links to (or copies of) it.
  EXPECT_TRUE(fs::exists(run / "pretrain" / "shared" / "pretrain" / "policy.pt"));
  for (const char* seed : {"seed_0", "seed_1"}) {
    EXPECT_EQ(read_file((run / seed / "shared" / "pretrain" / "policy.pt").string()),
              read_file((run / "pretrain" / "shared" / "pretrain" / "policy.pt").string()));
    EXPECT_FALSE(fs::exists(run / seed / "shared" / "pretrain" / "corpus.h5"));  // not trained again
    EXPECT_TRUE(fs::exists(run / seed / "recap" / seed / "round_1" / "policy.pt"));
  }
  // The report is rebuilt from study.json alone: a complete study reruns nothing on --resume.
  const std::string before = read_file((run / "seed_1" / "seed_done.json").string());
  auto r = run_command(study_command(run, "--resume"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(read_file((run / "seed_1" / "seed_done.json").string()), before);
}

// A study killed once its first seed is finished resumes to the same study.json, keeping seed 0.
TEST_F(TinyStudy, KilledAfterItsFirstSeedResumesToTheSameStudy) {
  const fs::path run = dir_ / "killed";
  const pid_t pid = pace::testing_support::spawn(kPace, {}, study_args(run, ""), (dir_ / "killed.log").string());
  const fs::path first_done = run / "seed_0" / "seed_done.json";
  for (int i = 0; i < 6000 && !fs::exists(first_done); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid) FAIL() << "the study ended before it was killed";
  }
  ASSERT_TRUE(fs::exists(first_done));
  ::kill(pid, SIGKILL);
  pace::testing_support::wait_for(pid, 30);
  ASSERT_FALSE(fs::exists(run / "seed_1" / "seed_done.json")) << "seed 1 finished before the kill";
  ASSERT_FALSE(fs::exists(run / "study.json"));
  const std::string seed0 = read_file(first_done.string());
  auto r = run_command(study_command(run, "--resume"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(read_file(first_done.string()), seed0);  // kept, not run again
  EXPECT_EQ(read_file((run / "study.json").string()), read_file((dir_ / "one" / "study.json").string()));
}

// A finished study resumed with one more method runs that method's loop and development
// evaluation on every seed, and keeps every other method's files and figures.
TEST_F(TinyStudy, AMethodAddedOnResumeRunsOnEveryFinishedSeed) {
  const fs::path run = dir_ / "more";
  fs::copy(dir_ / "one", run, fs::copy_options::recursive);
  const std::string sft0 = read_file((run / "seed_0" / "development" / "sft.json").string());
  auto r = run_command(study_command(run, "--resume --methods sft,filtered-bc,recap,filtered-bc-latest"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* seed : {"seed_0", "seed_1"}) {
    EXPECT_TRUE(fs::exists(run / seed / "development" / "filtered-bc-latest.json")) << seed;
    EXPECT_TRUE(fs::exists(run / seed / "filtered-bc-latest" / seed / "round_1" / "policy.pt")) << seed;
  }
  EXPECT_EQ(read_file((run / "seed_0" / "development" / "sft.json").string()), sft0);
  const json before = json::parse(read_file((dir_ / "one" / "study.json").string()));
  const json after = json::parse(read_file((run / "study.json").string()));
  EXPECT_EQ(after.at("seeds").get<std::vector<int64_t>>(), (std::vector<int64_t>{0, 1}));
  ASSERT_EQ(after.at("methods").size(), before.at("methods").size() + 1);
  for (size_t i = 0; i < before.at("methods").size(); ++i) {
    EXPECT_EQ(after.at("methods")[i], before.at("methods")[i]) << i;
  }
}

TEST_F(TinyStudy, TwoRanksGiveTheSameStudyAsOne) {
  const fs::path run = dir_ / "ranks";
  const int port = pace::testing_support::free_port();
  auto r = run_command(kPace + " launch --nproc 2 --master-port " + std::to_string(port) + " -- " + study_args(run, ""));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(read_file((run / "study.json").string()), read_file((dir_ / "one" / "study.json").string()));
  // Each rank ran one seed: rank 1's seed has its own loop folder, finished.
  EXPECT_TRUE(fs::exists(run / "seed_1" / "seed_done.json"));
}

TEST_F(TinyStudy, FinishedOnlyReportsAPartialStudyHonestly) {
  const fs::path run = dir_ / "partial";
  fs::create_directories(run);
  // The finished seed 0 of the complete study, alone: the others did not run.
  for (const char* f : {"config.toml", "config.hash"}) fs::copy_file(dir_ / "one" / f, run / f);
  fs::copy(dir_ / "one" / "seed_0", run / "seed_0", fs::copy_options::recursive);
  auto r = run_command(kPace + " --log-level warn study --config " + config_ + " --seeds 0-2 --out " + run.string() +
                       " --finished-only");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const json study = json::parse(read_file((run / "study.json").string()));
  EXPECT_EQ(study.at("seeds").get<std::vector<int64_t>>(), std::vector<int64_t>{0});
  EXPECT_EQ(study.at("seeds_requested").get<int64_t>(), 3);
  EXPECT_NE(read_file((run / "report.md").string()).find("1 of 3 seeds"), std::string::npos);
  EXPECT_FALSE(fs::exists(run / "seed_1"));  // nothing ran
}

// Bad input: one line naming what and where, exit 1, no folder written.
TEST_F(TinyStudy, BadInputIsOneLineAndWritesNothing) {
  const fs::path overlap_config = dir_ / "overlap.toml";
  {
    std::string text = read_file(config_);
    text.replace(text.find("first_state = 3000"), 18, "first_state = 1001");  // eval: 1000, 1001
    std::ofstream(overlap_config) << text;
  }
  const fs::path out = dir_ / "bad";
  struct Case {
    std::string args, expect;
  };
  const std::vector<Case> cases = {
      {"study --config " + overlap_config.string() + " --out " + out.string(), "overlap the evaluation states"},
      {"study --config " + config_ + " --methods sft,nope --out " + out.string(), "nope"},
      {"study --config " + config_ + " --seeds 5-3 --out " + out.string(), "empty"},
  };
  for (const Case& c : cases) {
    auto r = run_command(kPace + " " + c.args);
    EXPECT_EQ(r.exit_code, 1) << c.args << "\n" << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << r.output;
    EXPECT_FALSE(fs::exists(out)) << c.args;
  }
}

}  // namespace

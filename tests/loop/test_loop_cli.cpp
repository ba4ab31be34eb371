// `pace loop` on configs/quick.toml end to end, resume, the refusals, and `pace
// report`. One run of the quick loop is shared by the tests (it takes a minute
// or two).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "support/run_command.h"

namespace fs = std::filesystem;
using pace::testing_support::run_command;

namespace {

const std::string kPace = PACE_BINARY;
const std::string kQuick = std::string(PACE_SOURCE_DIR) + "/configs/quick.toml";

std::string read(const fs::path &p) {
  std::ifstream f(p);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// The table lines of `pace loop` / `pace report` output (from the header to the
// last row).
std::string table_of(const std::string &output) {
  const size_t start = output.find("Method ");
  if (start == std::string::npos)
    return "";
  std::string rest = output.substr(start);
  std::string table;
  std::stringstream ss(rest);
  std::string line;
  while (std::getline(ss, line)) {
    if (line.rfind("wrote", 0) == 0 || line.rfind("wall time", 0) == 0)
      break;
    table += line + "\n";
  }
  return table;
}

// CTest runs each TEST in its own process, so the quick loop and everything
// that inspects it live in one test: the loop runs once.
TEST(LoopCli, QuickLoopEndToEnd) {
  const fs::path dir_ = fs::temp_directory_path() /
                        ("pace_loop_test_" + std::to_string(::getpid()));
  fs::remove_all(dir_);
  fs::create_directories(dir_);
  const fs::path run_ = dir_ / "quick";
  auto first = run_command(kPace + " --log-level warn loop --config " + kQuick +
                           " --out " + run_.string());
  const auto *result_ = &first;
  ASSERT_EQ(result_->exit_code, 0) << result_->output;
  {
    SCOPED_TRACE("WritesEveryArtefactOfEveryRound");
    const fs::path r0 = run_ / "shared" / "seed_0" / "round_0";
    for (const char *f : {"demos.h5", "valid.h5", "policy.pt", "eval.json",
                          "eval_rollouts.h5"}) {
      EXPECT_TRUE(fs::exists(r0 / f)) << f;
    }
    for (const char *m : {"recap", "pace"}) {
      const fs::path r1 = run_ / m / "seed_0" / "round_1";
      for (const char *f :
           {"rollouts.h5", "critic.pt", "critic_metrics.json", "curves.json",
            "train.h5", "labels.h5", "policy.pt", "eval.json"}) {
        EXPECT_TRUE(fs::exists(r1 / f)) << m << "/" << f;
      }
    }
    // Only PACE routes; its decision and inputs are stored.
    EXPECT_TRUE(
        fs::exists(run_ / "pace" / "seed_0" / "round_1" / "router.json"));
    EXPECT_FALSE(
        fs::exists(run_ / "recap" / "seed_0" / "round_1" / "router.json"));
    const std::string router =
        read(run_ / "pace" / "seed_0" / "round_1" / "router.json");
    EXPECT_NE(router.find("success_rate"), std::string::npos);
    EXPECT_NE(router.find("task_success"), std::string::npos);
    EXPECT_TRUE(fs::exists(run_ / "config.toml"));
    EXPECT_TRUE(fs::exists(run_ / "config.hash"));
    EXPECT_TRUE(fs::exists(run_ / "pace.log"));
    EXPECT_EQ(read(run_ / "config.toml"), read(kQuick));
    // No temporary file is left behind.
    for (const auto &e : fs::recursive_directory_iterator(run_)) {
      EXPECT_EQ(e.path().string().find(".tmp."), std::string::npos) << e.path();
    }
  }

  {
    SCOPED_TRACE("PrintsTheMainTableAndWritesTheReport");
    const std::string table = table_of(result_->output);
    EXPECT_NE(table.find("Avg SR"), std::string::npos) << result_->output;
    for (const char *m : {"\nsft ", "\nrecap ", "\npace "})
      EXPECT_NE(table.find(m), std::string::npos) << m << table;
    const std::string report = read(run_ / "report.md");
    EXPECT_NE(report.find("## Main table"), std::string::npos);
    EXPECT_NE(report.find("## Task-wise SR"), std::string::npos);
    EXPECT_NE(report.find("## Router decisions"), std::string::npos);
    EXPECT_NE(report.find("pace vs recap"), std::string::npos);
    EXPECT_NE(report.find("pace vs sft"), std::string::npos);
    // The critic rows carry MAEs; SFT has no critic.
    EXPECT_TRUE(fs::exists(run_ / "figures" / "task_sr.png"));
    EXPECT_TRUE(fs::exists(run_ / "figures" / "sr_per_round.png"));
  }

  {
    SCOPED_TRACE("ReportRebuildsTheSameTableFromTheArtefacts");
    fs::remove(run_ / "report.md");
    auto r = run_command(kPace + " report " + run_.string());
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_TRUE(fs::exists(run_ / "report.md"));
    EXPECT_EQ(table_of(r.output), table_of(result_->output));
  }

  {
    SCOPED_TRACE("ResumeOfACompleteRunRedoesNothing");
    const fs::path policy = run_ / "pace" / "seed_0" / "round_1" / "policy.pt";
    const auto before = fs::last_write_time(policy);
    auto r = run_command(kPace + " --log-level warn loop --config " + kQuick +
                         " --out " + run_.string() + " --resume");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_EQ(fs::last_write_time(policy), before);
    EXPECT_EQ(table_of(r.output), table_of(result_->output));
  }

  {
    SCOPED_TRACE("ResumeAfterLosingAStepRedoesItWithTheSameNumbers");
    // As if the process had been killed after the labels were written.
    const fs::path eval = run_ / "pace" / "seed_0" / "round_1" / "eval.json";
    const std::string old = read(eval);
    // Lose the distilled policy and its evaluation: resume redoes both from the stored
    // inputs and, with the same seeds on one thread, gets the same numbers.
    fs::remove(eval);
    fs::remove(run_ / "pace" / "seed_0" / "round_1" / "policy.pt");
    auto r = run_command(kPace + " --log-level warn loop --config " + kQuick +
                         " --out " + run_.string() + " --resume");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_EQ(read(eval), old);
  }

  {
    SCOPED_TRACE("KilledAndResumedEndsWithTheSameNumbers");
    // SIGKILL the loop once PACE's Delta_1 exists (it is then in its critic training or
    // later), resume, and compare with the uninterrupted run.
    const fs::path killed = dir_ / "killed";
    const fs::path marker = killed / "pace" / "seed_0" / "round_1" / "rollouts.h5";
    const std::string script = "(" + kPace + " --log-level off loop --config " + kQuick + " --out " + killed.string() +
                               " > /dev/null 2>&1 & pid=$!; n=0; while [ ! -f " + marker.string() +
                               " ] && [ $n -lt 3000 ] && kill -0 $pid 2>/dev/null; do sleep 0.05; n=$((n+1)); done; " +
                               "kill -9 $pid 2>/dev/null; wait $pid 2>/dev/null; true)";
    run_command(script);
    EXPECT_FALSE(fs::exists(killed / "pace" / "seed_0" / "round_1" / "eval.json"));
    auto r = run_command(kPace + " --log-level warn loop --config " + kQuick + " --out " + killed.string() + " --resume");
    ASSERT_EQ(r.exit_code, 0) << r.output;
    for (const char* m : {"recap", "pace"}) {
      EXPECT_EQ(read(killed / m / "seed_0" / "round_1" / "eval.json"), read(run_ / m / "seed_0" / "round_1" / "eval.json"))
          << m;
    }
    EXPECT_EQ(read(killed / "shared" / "seed_0" / "round_0" / "eval.json"),
              read(run_ / "shared" / "seed_0" / "round_0" / "eval.json"));
    EXPECT_EQ(table_of(r.output), table_of(result_->output));
  }

  {
    SCOPED_TRACE("RefusesToOverwriteOrToResumeAnotherConfig");
    const std::string hash = read(run_ / "config.hash");
    auto again = run_command(kPace + " loop --config " + kQuick + " --out " +
                             run_.string());
    EXPECT_NE(again.exit_code, 0);
    EXPECT_NE(again.output.find("--resume"), std::string::npos) << again.output;
    const fs::path other = dir_ / "other.toml";
    {
      std::ofstream f(other);
      f << read(kQuick) << "\n# changed\n";
    }
    auto r = run_command(kPace + " loop --config " + other.string() +
                         " --out " + run_.string() + " --resume");
    EXPECT_NE(r.exit_code, 0);
    EXPECT_NE(r.output.find("another config"), std::string::npos) << r.output;
    EXPECT_EQ(read(run_ / "config.hash"), hash);
    EXPECT_EQ(read(run_ / "config.toml"), read(kQuick));
  }
  fs::remove_all(dir_);
}

TEST(LoopCli, BadConfigIsOneErrorAndWritesNothing) {
  const fs::path dir = fs::temp_directory_path() /
                       ("pace_loop_bad_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  {
    std::ofstream f(dir / "bad.toml");
    f << "[credit]\nq_pos = 1.5\n";
  }
  auto r = run_command(kPace + " loop --config " + (dir / "bad.toml").string() +
                       " --out " + (dir / "run").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("credit.q_pos"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "run"));
  {
    std::ofstream f(dir / "neg.toml");
    f << "[run]\nrounds = -2\n";
  }
  r = run_command(kPace + " loop --config " + (dir / "neg.toml").string() +
                  " --out " + (dir / "run").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("run.rounds"), std::string::npos) << r.output;
  r = run_command(kPace + " loop --config " + kQuick + " --out " +
                  (dir / "run").string() + " --methods sft,wat");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("wat"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "run"));
  r = run_command(kPace + " report " + dir.string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("not a pace loop run folder"), std::string::npos)
      << r.output;
  for (const char *verb : {"loop", "demo", "report"}) {
    auto h = run_command(kPace + " " + verb + " --help");
    EXPECT_EQ(h.exit_code, 0);
    EXPECT_NE(h.output.find("Example"), std::string::npos) << verb;
  }
  fs::remove_all(dir);
}

// The curriculum ablation (paper Table 3) and the filtered-BC baseline on the quick config.
TEST(LoopCli, CurriculumAblationAndFilteredBc) {
  const fs::path dir = fs::temp_directory_path() / ("pace_loop_curr_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::string text = read(kQuick);
  const std::string key = "methods = [\"sft\", \"recap\", \"pace\"]";
  ASSERT_NE(text.find(key), std::string::npos);
  text.replace(text.find(key), key.size(), "methods = [\"filtered-bc\", \"pace\"]\ncurriculum_ablation = true");
  {
    std::ofstream f(dir / "curr.toml");
    f << text;
  }
  auto r = run_command(kPace + " --log-level warn loop --config " + (dir / "curr.toml").string() + " --out " +
                       (dir / "run").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const fs::path r1 = dir / "run" / "pace" / "seed_0" / "round_1";
  for (const char* alt : {"curriculum_prcfg", "curriculum_facd"}) {
    EXPECT_TRUE(fs::exists(r1 / alt / "eval.json")) << alt;
  }
  // The router's branch is the loop's own policy; the other one was distilled separately.
  const std::string choice = read(r1 / "router.json").find("\"facd\"") != std::string::npos ? "facd" : "prcfg";
  const std::string other = choice == "facd" ? "prcfg" : "facd";
  EXPECT_EQ(read(r1 / ("curriculum_" + choice) / "eval.json"), read(r1 / "eval.json"));
  EXPECT_TRUE(fs::exists(r1 / ("curriculum_" + other) / "policy.pt"));
  // Filtered BC trains no critic: demos plus its successful rollouts only.
  const fs::path f1 = dir / "run" / "filtered-bc" / "seed_0" / "round_1";
  EXPECT_TRUE(fs::exists(f1 / "policy.pt"));
  EXPECT_TRUE(fs::exists(f1 / "eval.json"));
  EXPECT_FALSE(fs::exists(f1 / "critic.pt"));
  const std::string report = read(dir / "run" / "report.md");
  EXPECT_NE(report.find("## Curriculum ablation"), std::string::npos);
  EXPECT_NE(report.find("| filtered-bc |"), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace

// `pace loop` on configs/quick.toml end to end, resume, the refusals, and `pace report`.
// One run of the quick loop is shared by the QuickLoop tests (it takes a minute or two).
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "data/labels_store.h"
#include "eval/rollout_evaluation.h"
#include "support/run_command.h"

namespace fs = std::filesystem;
using namespace pace;
using pace::testing_support::CommandResult;
using pace::testing_support::run_command;

namespace {

const std::string kPace = PACE_BINARY;
const std::string kQuick = std::string(PACE_SOURCE_DIR) + "/configs/quick.toml";

std::string read(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// The table lines of `pace loop` / `pace report` output (from the header to the
// last row).
std::string table_of(const std::string& output) {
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

// One run of the quick loop, shared by the tests of this program: CTest runs the program
// once (tests/CMakeLists.txt, one CTest entry per program), and gtest runs its cases in
// order in that process, so the loop runs once in SetUpTestSuite. Each case leaves the run
// folder as it found it.
class QuickLoop : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pace_loop_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    run_ = dir_ / "quick";
    first_ =
        new CommandResult(run_command(kPace + " --log-level warn loop --config " + kQuick + " --out " + run_.string()));
  }
  static void TearDownTestSuite() {
    fs::remove_all(dir_);
    delete first_;
    first_ = nullptr;
  }
  void SetUp() override { ASSERT_EQ(first_->exit_code, 0) << first_->output; }

  static std::string resume() {
    auto r = run_command(kPace + " --log-level warn loop --config " + kQuick + " --out " + run_.string() + " --resume");
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return r.output;
  }
  static fs::path round1(const std::string& method) { return run_ / method / "seed_0" / "round_1"; }

  static fs::path dir_, run_;
  static CommandResult* first_;
};
fs::path QuickLoop::dir_, QuickLoop::run_;
CommandResult* QuickLoop::first_ = nullptr;

TEST_F(QuickLoop, WritesEveryArtefactOfEveryRound) {
  const fs::path r0 = run_ / "shared" / "seed_0" / "round_0";
  for (const char* f : {"demos.h5", "valid.h5", "policy.pt", "eval.json", "eval_rollouts.h5"}) {
    EXPECT_TRUE(fs::exists(r0 / f)) << f;
  }
  for (const char* m : {"recap", "pace"}) {
    for (const char* f : {"rollouts.h5", "critic.pt", "critic_metrics.json", "curves.json", "train.h5", "labels.h5",
                          "policy.pt", "eval.json"}) {
      EXPECT_TRUE(fs::exists(round1(m) / f)) << m << "/" << f;
    }
  }
  // Only PACE routes; its decision and inputs are stored.
  EXPECT_TRUE(fs::exists(round1("pace") / "router.json"));
  EXPECT_FALSE(fs::exists(round1("recap") / "router.json"));
  const std::string router = read(round1("pace") / "router.json");
  EXPECT_NE(router.find("success_rate"), std::string::npos);
  EXPECT_NE(router.find("task_success"), std::string::npos);
  EXPECT_TRUE(fs::exists(run_ / "config.toml"));
  EXPECT_TRUE(fs::exists(run_ / "config.hash"));
  EXPECT_TRUE(fs::exists(run_ / "pace.log"));
  EXPECT_EQ(read(run_ / "config.toml"), read(kQuick));
  // No temporary file is left behind.
  for (const auto& e : fs::recursive_directory_iterator(run_)) {
    EXPECT_EQ(e.path().string().find(".tmp."), std::string::npos) << e.path();
  }
}

TEST_F(QuickLoop, LabelsHoldEveryColumnOfTheLabelsFormat) {
  // The loop labels through the same function as `pace credit label`.
  const LabelsFile labels = read_labels((round1("pace") / "labels.h5").string());
  ASSERT_FALSE(labels.episodes.empty());
  for (const auto& [name, l] : labels.episodes) {
    for (const char* col : {"cost_target", "cost_raw", "cost_hat", "progress_pred", "credit"}) {
      EXPECT_EQ(l.floats.count(col), 1u) << name << " " << col;
    }
    for (const char* col : {"phase_pred", "condition"}) EXPECT_EQ(l.ints.count(col), 1u) << name << " " << col;
  }
  EXPECT_EQ(labels.string_attrs.at("critic_variant"), "full");
}

TEST_F(QuickLoop, EvalJsonIsTheEvaluationResult) {
  const eval::EvalResult r = eval::EvalResult::load((round1("pace") / "eval.json").string());
  EXPECT_EQ(r.method, "pace");
  EXPECT_EQ(r.training_seed, 0);
  EXPECT_EQ(r.round, 1);
  EXPECT_EQ(r.tasks.size(), 2u);  // quick.toml: tasks 0 and 3
  EXPECT_EQ(r.trials, 8);         // 4 evaluation states per task
  EXPECT_EQ(r.first_init_state, 1000);
  const eval::EvalResult r0 = eval::EvalResult::load((run_ / "shared" / "seed_0" / "round_0" / "eval.json").string());
  EXPECT_EQ(r0.method, "sft");
  EXPECT_EQ(r0.guidance, "none");
}

TEST_F(QuickLoop, PrintsTheMainTableAndWritesTheReport) {
  const std::string table = table_of(first_->output);
  EXPECT_NE(table.find("Avg SR"), std::string::npos) << first_->output;
  for (const char* m : {"\nSFT ", "\nReCAP ", "\nPACE "}) EXPECT_NE(table.find(m), std::string::npos) << m << table;
  const std::string report = read(run_ / "report.md");
  EXPECT_NE(report.find("## Main table"), std::string::npos);
  EXPECT_NE(report.find("| PACE |"), std::string::npos);  // the registry's display names
  EXPECT_NE(report.find("| ReCAP |"), std::string::npos);
  EXPECT_NE(report.find("## Task-wise SR"), std::string::npos);
  EXPECT_NE(report.find("## Router decisions"), std::string::npos);
  // The final critics' error by outcome, from critic_metrics.json's per_outcome groups.
  const size_t outcomes = report.find("## Critic error by outcome");
  ASSERT_NE(outcomes, std::string::npos);
  EXPECT_NE(report.find("| PACE |", outcomes), std::string::npos);
  const std::string metrics = read(round1("pace") / "critic_metrics.json");
  EXPECT_NE(metrics.find("\"per_outcome\""), std::string::npos);
  EXPECT_NE(report.find("PACE vs ReCAP"), std::string::npos);
  EXPECT_NE(report.find("PACE vs SFT"), std::string::npos);
  EXPECT_TRUE(fs::exists(run_ / "figures" / "task_sr.png"));
  EXPECT_TRUE(fs::exists(run_ / "figures" / "sr_per_round.png"));
}

TEST_F(QuickLoop, ReportRebuildsTheSameTableFromTheArtefacts) {
  fs::remove(run_ / "report.md");
  auto r = run_command(kPace + " report " + run_.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(run_ / "report.md"));
  EXPECT_EQ(table_of(r.output), table_of(first_->output));
}

TEST_F(QuickLoop, ResumeOfACompleteRunRedoesNothing) {
  const fs::path policy = round1("pace") / "policy.pt";
  const auto before = fs::last_write_time(policy);
  const std::string output = resume();
  EXPECT_EQ(fs::last_write_time(policy), before);
  EXPECT_EQ(table_of(output), table_of(first_->output));
}

TEST_F(QuickLoop, ResumeAfterLosingAStepRedoesItWithTheSameNumbers) {
  // As if the process had been killed after the labels were written: resume redoes the
  // distilled policy and its evaluation from the stored inputs and, with the same seeds on
  // one thread, gets the same numbers.
  const fs::path eval = round1("pace") / "eval.json";
  const std::string old = read(eval);
  fs::remove(eval);
  fs::remove(round1("pace") / "policy.pt");
  resume();
  EXPECT_EQ(read(eval), old);
}

TEST_F(QuickLoop, KilledAndResumedEndsWithTheSameNumbers) {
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
    EXPECT_EQ(read(killed / m / "seed_0" / "round_1" / "eval.json"), read(round1(m) / "eval.json")) << m;
  }
  EXPECT_EQ(read(killed / "shared" / "seed_0" / "round_0" / "eval.json"),
            read(run_ / "shared" / "seed_0" / "round_0" / "eval.json"));
  EXPECT_EQ(table_of(r.output), table_of(first_->output));
}

TEST_F(QuickLoop, RefusesToOverwriteOrToResumeAnotherConfig) {
  const std::string hash = read(run_ / "config.hash");
  auto again = run_command(kPace + " loop --config " + kQuick + " --out " + run_.string());
  EXPECT_NE(again.exit_code, 0);
  EXPECT_NE(again.output.find("--resume"), std::string::npos) << again.output;
  const fs::path other = dir_ / "other.toml";
  {
    std::ofstream f(other);
    f << read(kQuick) << "\n# changed\n";
  }
  auto r = run_command(kPace + " loop --config " + other.string() + " --out " + run_.string() + " --resume");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("another config"), std::string::npos) << r.output;
  EXPECT_EQ(read(run_ / "config.hash"), hash);
  EXPECT_EQ(read(run_ / "config.toml"), read(kQuick));
}

// A run's JSON artefacts edited or corrupted (issue 15): `pace report` ends in one line that
// names the file, exit 1. Fields of the wrong type used to end in nlohmann's message alone.
TEST_F(QuickLoop, AMangledArtefactIsOneErrorNamingTheFile) {
  for (const fs::path& file : {round1("pace") / "router.json", round1("recap") / "critic_metrics.json",
                               round1("pace") / "credit_eval.json"}) {
    if (!fs::exists(file)) continue;  // credit_eval.json only where [loop] evaluates credit
    const std::string kept = read(file);
    struct Restore {
      fs::path file;
      std::string text;
      ~Restore() { std::ofstream(file, std::ios::trunc) << text; }
    } restore{file, kept};
    for (const std::string& mangled :
         {std::string("{\"choice\": 3, \"success_rate\": [], \"overall\": 1, \"per_task\": 2}"),
          kept.substr(0, kept.size() / 2)}) {
      std::ofstream(file, std::ios::trunc) << mangled;
      auto r = run_command(kPace + " --log-level off report " + run_.string());
      EXPECT_EQ(r.exit_code, 1) << file << ":\n" << r.output;
      const size_t at = r.output.find("pace: error: " + file.string() + ": ");
      EXPECT_NE(at, std::string::npos) << r.output;
      EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
    }
  }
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
  EXPECT_NE(report.find("| Filtered BC |"), std::string::npos);
  fs::remove_all(dir);
}

// [eval] every_round = false: the intermediate round is distilled and routed but not
// evaluated, except for the method whose curriculum ablation compares both objectives at
// every round; [credit_eval] methods checks the critics of the methods it names only.
TEST(LoopCli, LastRoundOnlyEvaluationAndCreditEvalMethods) {
  const fs::path dir = fs::temp_directory_path() / ("pace_loop_last_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::string text = read(kQuick);
  auto replace = [&text](const std::string& from, const std::string& to) {
    ASSERT_NE(text.find(from), std::string::npos) << from;
    text.replace(text.find(from), from.size(), to);
  };
  replace("rounds = 1", "rounds = 2");
  replace("methods = [\"sft\", \"recap\", \"pace\"]", "methods = [\"recap\", \"pace\"]\ncurriculum_ablation = true");
  replace("[eval]\n", "[eval]\nevery_round = false\n");
  text += "\n[credit_eval]\nenabled = true\nframes_per_episode = 1\nrollouts = 2\nmethods = [\"pace\"]\n";
  {
    std::ofstream f(dir / "last.toml");
    f << text;
  }
  auto r = run_command(kPace + " --log-level warn loop --config " + (dir / "last.toml").string() + " --out " +
                       (dir / "run").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const fs::path recap = dir / "run" / "recap" / "seed_0", pace = dir / "run" / "pace" / "seed_0";
  EXPECT_TRUE(fs::exists(recap / "round_1" / "policy.pt"));
  EXPECT_FALSE(fs::exists(recap / "round_1" / "eval.json"));
  EXPECT_TRUE(fs::exists(recap / "round_2" / "eval.json"));
  EXPECT_TRUE(fs::exists(pace / "round_1" / "eval.json"));  // the curriculum ablation compares at round 1
  EXPECT_TRUE(fs::exists(pace / "round_1" / "curriculum_prcfg" / "eval.json"));
  EXPECT_TRUE(fs::exists(pace / "round_2" / "eval.json"));
  // Delta_1 is collected once per seed (same round-0 policy, states and seed) and copied.
  EXPECT_TRUE(fs::exists(dir / "run" / "shared" / "seed_0" / "round_0" / "delta_1.h5"));
  EXPECT_EQ(read(recap / "round_1" / "rollouts.h5"), read(pace / "round_1" / "rollouts.h5"));
  for (const char* round : {"round_1", "round_2"}) {
    EXPECT_TRUE(fs::exists(pace / round / "credit_eval.json")) << round;
    EXPECT_FALSE(fs::exists(recap / round / "credit_eval.json")) << round;
  }
  const std::string report = read(dir / "run" / "report.md");
  // ReCAP's unevaluated round 1 is a dash in the per-round table; its final row is round 2's.
  const size_t per_round = report.find("## Avg SR (%) per round");
  ASSERT_NE(per_round, std::string::npos);
  const size_t recap_row = report.find("| ReCAP | 0 |", per_round);
  ASSERT_NE(recap_row, std::string::npos);
  const std::string row = report.substr(recap_row, report.find('\n', recap_row) - recap_row);
  EXPECT_EQ(std::count(row.begin(), row.end(), '-'), 1) << row;
  EXPECT_NE(report.find("| PACE | 0 | 1 |", report.find("## Router decisions")), std::string::npos);
  EXPECT_NE(report.find("## Credit against Monte-Carlo"), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace

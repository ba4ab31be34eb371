// Hostile files through the real program, as a user meets them: stores, checkpoints and
// configs with random bytes changed. Every run must end by itself with exit 0 or 1 and at
// most a few lines of output: no signal, no hang. Plus the stores that crashed or hung
// `pace data validate` before issue 15 (tests/data/hostile/).
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "support/hostile_stores.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;
const std::string kPace = std::string(PACE_BINARY) + " --log-level off";
const fs::path kHostile = fs::path(PACE_SOURCE_DIR) / "tests" / "data" / "hostile";

using testing_support::read_bytes;
using testing_support::write_bytes;

int count_lines(const std::string& text) {
  int n = 0;
  for (char c : text) n += c == '\n';
  return n + (!text.empty() && text.back() != '\n');
}

class HostileCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = testing_support::scratch_dir("hostile_cli");
    demos_ = (dir_ / "demos.h5").string();
    auto r =
        run_command(kPace + " sim collect --tasks 0 --episodes 2 --policy expert --seed 1 --obs state --out " + demos_);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    std::ofstream(dir_ / "tiny.toml") << "[critic]\nstage1_epochs = 1\nstage2_epochs = 1\n";
    critic_ = (dir_ / "critic.pt").string();
    r = run_command(kPace + " critic train --data " + demos_ + " --variant raw --config " +
                    (dir_ / "tiny.toml").string() + " --out " + critic_);
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }

  // Runs the command on `input`; it must finish within 60 s with exit 0 or 1 and <= 3 lines.
  static void expect_clean_outcome(const std::string& command, const std::string& input) {
    auto r = run_command("timeout -s KILL 60 " + command);
    EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 1)
        << input << ": exit " << r.exit_code << " (-1: a signal, 137: killed after 60 s)\n"
        << r.output;
    EXPECT_LE(count_lines(r.output), 3) << input << ":\n" << r.output;
    if (r.exit_code == 1) {
      EXPECT_NE(r.output.find(input), std::string::npos) << r.output;
    }
  }

  // `copies` copies of `original` with 1..64 random bytes changed, each given to `command`
  // (where @ stands for the copy's path).
  static void mutate_and_run(const std::string& original, const std::string& suffix, int copies, unsigned seed,
                             const std::string& command) {
    const std::string bytes = read_bytes(original);
    std::mt19937 rng(seed);
    for (int i = 0; i < copies; ++i) {
      std::string changed = bytes;
      const int n = 1 + static_cast<int>(rng() % 64);
      for (int c = 0; c < n; ++c) changed[rng() % changed.size()] = static_cast<char>(rng() % 256);
      const std::string path = (dir_ / ("mutated_" + std::to_string(seed) + "_" + std::to_string(i) + suffix)).string();
      write_bytes(path, changed);
      std::string run = command;
      run.replace(run.find('@'), 1, path);
      expect_clean_outcome(run, path);
    }
  }

  static fs::path dir_;
  static std::string demos_, critic_;
};

fs::path HostileCli::dir_;
std::string HostileCli::demos_, HostileCli::critic_;

TEST_F(HostileCli, StoresThatCrashedLibhdf5BeforeAreACleanError) {
  for (const auto& [name, bytes] : testing_support::hostile_stores(kHostile)) {
    const std::string path = (dir_ / (name + ".h5")).string();
    write_bytes(path, bytes);
    auto r = run_command("timeout -s KILL 60 " + kPace + " data validate " + path);
    // validate's own format: the problem, then "N problem(s) found".
    EXPECT_EQ(r.exit_code, 1) << name << ":\n" << r.output;
    EXPECT_LE(count_lines(r.output), 2) << r.output;
    // "pace: invalid: F: ..." from validate, or "pace: error: F: ..." from the crash guard.
    EXPECT_EQ(r.output.rfind("pace: ", 0), 0u) << r.output;
    EXPECT_NE(r.output.find(path + ":"), std::string::npos) << r.output;
  }
}

TEST_F(HostileCli, MutatedStores) { mutate_and_run(demos_, ".h5", 10, 1, kPace + " data validate @"); }

TEST_F(HostileCli, MutatedCheckpoints) {
  mutate_and_run(critic_, ".pt", 6, 2, kPace + " critic eval --critic @ --data " + demos_);
}

TEST_F(HostileCli, MutatedConfigs) {
  const std::string config = (fs::path(PACE_SOURCE_DIR) / "configs" / "quick.toml").string();
  // `credit label` reads the config's [credit] and is quick when the config survives.
  mutate_and_run(config, ".toml", 6, 3,
                 kPace + " credit label --critic " + critic_ + " --data " + demos_ + " --out " +
                     (dir_ / "labels.h5").string() + " --config @");
}

}  // namespace
}  // namespace pace

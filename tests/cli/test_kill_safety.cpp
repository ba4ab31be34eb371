// Kill -9 at several moments of every command that writes a file: afterwards the output is
// either complete or absent (a previous one stays as it was), never a half file under the
// final name; the next run removes the temporaries the killed ones left.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/error.h"
#include "critic/critic.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "data/validation.h"
#include "policy/policy.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;
const std::string kPace = std::string(PACE_BINARY) + " --log-level off";

class KillSafety : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = testing_support::scratch_dir("kill_safety");
    auto r = run_command(kPace +
                         " sim collect --tasks 0 --episodes 3 --policy expert --noise 0.3 --seed 1 --obs state --out " +
                         path("demos.h5"));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const std::string toml = path("small.toml");
    r = run_command("printf '[critic]\\nstage1_epochs = 4\\nstage2_epochs = 2\\n' > " + toml);
    r = run_command(kPace + " critic train --data " + path("demos.h5") + " --variant raw --config " + toml + " --out " +
                    path("critic.pt"));
    ASSERT_EQ(r.exit_code, 0) << r.output;
  }
  static std::string path(const std::string& name) { return (dir_ / name).string(); }

  // Runs `command` (which writes `out`) and kills it with SIGKILL after `seconds`.
  static void kill_after(const std::string& command, double seconds) {
    run_command("(" + command + " >/dev/null 2>&1 & pid=$!; sleep " + std::to_string(seconds) +
                "; kill -9 $pid 2>/dev/null; wait $pid 2>/dev/null; true)");
  }

  static std::vector<std::string> temporaries(const std::string& out) {
    std::vector<std::string> found;
    const std::string prefix = fs::path(out).filename().string() + ".tmp.";
    for (const auto& entry : fs::directory_iterator(fs::path(out).parent_path())) {
      if (entry.path().filename().string().rfind(prefix, 0) == 0) found.push_back(entry.path().string());
    }
    return found;
  }

  // Runs the command to the end once to time it, then kills it at 20, 50, 80 and 95% of that
  // time (so the moments fall in loading, working and writing whatever the machine's load),
  // runs it to the end again, and kills it once more with the complete output in place.
  // `complete` fails when the output is not whole.
  static void check_command(const std::string& name, const std::string& command, const std::string& out,
                            const std::function<void(const std::string&)>& complete) {
    fs::remove(out);
    const auto start = std::chrono::steady_clock::now();
    auto r = run_command(command);
    const double full_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    ASSERT_EQ(r.exit_code, 0) << name << ": " << r.output;
    complete(out);
    fs::remove(out);
    for (double fraction : {0.2, 0.5, 0.8, 0.95}) {
      kill_after(command, fraction * full_s);
      if (fs::exists(out)) {
        SCOPED_TRACE(name + " killed at " + std::to_string(fraction) + " of its run left " + out);
        complete(out);
      }
    }
    r = run_command(command);
    ASSERT_EQ(r.exit_code, 0) << name << ": " << r.output;
    complete(out);
    EXPECT_TRUE(temporaries(out).empty()) << name << " left " << temporaries(out).front();
    kill_after(command, 0.9 * full_s);
    ASSERT_TRUE(fs::exists(out)) << name << ": the previous output is gone";
    complete(out);
  }

  static fs::path dir_;
};

fs::path KillSafety::dir_;

void complete_store(const std::string& out) {
  ValidationReport report = validate_store(out);
  ASSERT_TRUE(report.ok()) << report.problems.front();
  EXPECT_GT(report.episodes_checked, 0);
}

TEST_F(KillSafety, SimCollect) {
  const std::string out = path("collected.h5");
  check_command(
      "sim collect",
      kPace + " sim collect --tasks 0,1 --episodes 3 --policy expert --noise 0.3 --seed 2 --obs state --out " + out,
      out, complete_store);
}

TEST_F(KillSafety, DataImport) {
  const std::string out = path("imported.h5");
  check_command("data import", kPace + " data import " + path("demos.h5") + " --format robomimic --out " + out, out,
                complete_store);
}

TEST_F(KillSafety, CriticTrain) {
  const std::string out = path("trained_critic.pt");
  check_command("critic train",
                kPace + " critic train --data " + path("demos.h5") + " --variant raw --config " + path("small.toml") +
                    " --out " + out,
                out, [](const std::string& p) { EXPECT_NO_THROW(Critic::load(p)); });
}

TEST_F(KillSafety, PolicyTrain) {
  const std::string out = path("policy.pt");
  check_command("policy train",
                kPace + " policy train --data " + path("demos.h5") + " --objective sft --steps 150 --out " + out, out,
                [](const std::string& p) { EXPECT_NO_THROW(Policy::load(p)); });
}

TEST_F(KillSafety, CreditLabel) {
  const std::string out = path("labels.h5");
  check_command("credit label",
                kPace + " credit label --critic " + path("critic.pt") + " --data " + path("demos.h5") + " --out " + out,
                out, [](const std::string& p) {
                  LabelsFile labels = read_labels(p);
                  EpisodeReader data(path("demos.h5"));
                  EXPECT_NO_THROW(check_labels_match(labels, p, data));
                  EXPECT_EQ(labels.episodes.size(), 3u);
                });
}

}  // namespace
}  // namespace pace

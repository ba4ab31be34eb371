// `pace critic train|eval` and `pace credit label` end to end on a small store.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "credit/credit_labels.h"
#include "critic_test_data.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

using testing_support::run_command;

class CriticCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = testing_support::scratch_dir("critic_cli");
    Rng rng(4);
    {
      EpisodeWriter w = EpisodeWriter::create(path("data.h5"));
      std::vector<std::string> names;
      for (int i = 0; i < 8; ++i) {
        for (int64_t task : {0, 1}) {
          Episode e = critic_test::progress_task(task, i % 4 != 0, rng);
          if (i == 1) e.info.source = EpisodeSource::kDemo;
          names.push_back(w.add(e));
        }
      }
      w.set_mask("valid", {names[0], names[1], names[2]});
      w.set_mask("train", std::vector<std::string>(names.begin() + 3, names.end()));
      w.commit();
    }
    {
      // Same tasks, but a 4-D state: a checkpoint trained above does not fit it.
      EpisodeWriter w = EpisodeWriter::create(path("wide.h5"));
      Episode e = critic_test::progress_task(0, true, rng);
      e.float_obs["state"] = NdArray<float>({e.length(), 4}, 0.5f);
      w.add(e);
      w.commit();
    }
    write_text_file_atomically(
        path("small.toml"),
        "[critic]\nframe_dim = 16\nvector_hidden = 16\nkey_embed = 16\nwindow_radius = 3\n"
        "temporal_layers = 1\ntemporal_heads = 2\ntemporal_ff = 32\nmotion_dim = 16\nhidden_dim = 16\n"
        "base_hidden = 32\ncorrection_hidden = 16\nnum_bins = 51\nstage1_epochs = 3\nstage2_epochs = 2\n"
        "[policy]\nwhatever = 1\n");
    write_text_file_atomically(path("typo.toml"), "[critic]\nframe_dimm = 16\n");
    auto r = run_command(bin() + " critic train --data " + path("data.h5") + " --out " + path("critic.pt") +
                         " --config " + path("small.toml") + " --seed 3");
    train_output_ = r.output;
    train_exit_ = r.exit_code;
  }
  static void TearDownTestSuite() { std::filesystem::remove_all(dir_); }
  static std::string path(const std::string& name) { return (dir_ / name).string(); }
  static std::string bin() { return PACE_BINARY; }

  static std::filesystem::path dir_;
  static std::string train_output_;
  static int train_exit_;
};
std::filesystem::path CriticCli::dir_;
std::string CriticCli::train_output_;
int CriticCli::train_exit_ = -1;

TEST_F(CriticCli, TrainWritesACheckpoint) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  EXPECT_TRUE(std::filesystem::exists(path("critic.pt")));
  EXPECT_NE(train_output_.find("valid loss"), std::string::npos) << train_output_;  // per-epoch validation figures
  EXPECT_NE(train_output_.find("3 validation episodes"), std::string::npos) << train_output_;
}

TEST_F(CriticCli, EvalPrintsMetricsInJson) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  auto r = run_command(bin() + " --log-level warn critic eval --critic " + path("critic.pt") + " --data " +
                       path("data.h5") + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto j = nlohmann::json::parse(r.output);
  EXPECT_EQ(j["overall"]["episodes"].get<int>(), 3);  // mask/valid by default
  EXPECT_TRUE(j["overall"]["cost_hat"]["heldout_mae"].is_number());
  EXPECT_TRUE(j["per_task"].contains("0"));
  auto all =
      run_command(bin() + " critic eval --critic " + path("critic.pt") + " --data " + path("data.h5") + " --split all");
  ASSERT_EQ(all.exit_code, 0) << all.output;
  EXPECT_NE(all.output.find("16 ep"), std::string::npos) << all.output;
}

TEST_F(CriticCli, CreditLabelWritesEveryColumn) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  auto r = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("data.h5") +
                       " --out " + path("labels.h5") + " --horizon 5 --q-pos 0.25");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  LabelsFile labels = read_labels(path("labels.h5"));
  EpisodeReader reader(path("data.h5"));
  EXPECT_NO_THROW(check_labels_match(labels, path("labels.h5"), reader));
  EXPECT_DOUBLE_EQ(labels.number_attrs.at("horizon"), 5.0);
  EXPECT_DOUBLE_EQ(labels.number_attrs.at("q_pos"), 0.25);
  EXPECT_DOUBLE_EQ(labels.number_attrs.at("gamma"), 1.0);
  EXPECT_EQ(labels.string_attrs.at("credit_source"), "cost");  // the paper's eq (10) on C_hat by default
  EXPECT_TRUE(nlohmann::json::parse(labels.string_attrs.at("thresholds")).contains("tasks"));
  int positives = 0, negatives = 0;
  for (const auto& [name, l] : labels.episodes) {
    for (const char* col : {"cost_target", "cost_raw", "cost_hat", "progress_pred", "credit"})
      EXPECT_EQ(l.floats.count(col), 1u) << col;
    for (const char* col : {"phase_pred", "condition"}) EXPECT_EQ(l.ints.count(col), 1u) << col;
    for (int16_t c : l.ints.at("condition")) {
      EXPECT_TRUE(c == 0 || c == 1 || c == 2);
      positives += c == 1;
      negatives += c == 2;
    }
    for (int16_t p : l.ints.at("phase_pred")) EXPECT_TRUE(p >= 0 && p < 3);
  }
  EXPECT_GT(positives, 0);
  EXPECT_GT(negatives, 0);
  // cost_target in return units: the first frame of a success is its length (gamma 1).
  const auto& episodes = reader.episodes();
  const auto& info = *std::find_if(episodes.begin(), episodes.end(), [](const EpisodeInfo& e) { return e.success; });
  EXPECT_FLOAT_EQ(labels.episodes.at(info.name).floats.at("cost_target")[0], static_cast<float>(info.num_samples));
  // credit is eq (10) of the stored cost_hat with the critic's gamma and the task's C_fail.
  for (const auto& e : episodes) {
    const auto& l = labels.episodes.at(e.name);
    std::vector<double> hat(l.floats.at("cost_hat").begin(), l.floats.at("cost_hat").end());
    std::vector<double> expect = credit_scores(hat, e.success, 80.0, 1.0, 5);
    for (size_t t = 0; t < hat.size(); ++t)
      ASSERT_NEAR(l.floats.at("credit")[t], expect[t], 1e-3) << e.name << " t " << t;
  }
}

TEST_F(CriticCli, CreditLabelReadsTheCreditSectionOfAConfig) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  {
    // Other sections belong to other commands; [credit] overlays the defaults, flags win.
    std::ofstream f(path("credit.toml"));
    f << "[critic]\nframe_dim = 999\n[credit]\nhorizon = 3\nq_neg = 0.2\n";
  }
  auto r = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("data.h5") +
                       " --out " + path("labels_cfg.h5") + " --config " + path("credit.toml") + " --q-pos 0.4");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  LabelsFile labels = read_labels(path("labels_cfg.h5"));
  EXPECT_DOUBLE_EQ(labels.number_attrs.at("horizon"), 3.0);   // from the file
  EXPECT_DOUBLE_EQ(labels.number_attrs.at("q_neg"), 0.2);     // from the file
  EXPECT_DOUBLE_EQ(labels.number_attrs.at("q_pos"), 0.4);     // the flag
  EXPECT_DOUBLE_EQ(labels.number_attrs.at("rho_fail"), 0.3);  // the default
  {
    std::ofstream f(path("credit_typo.toml"));
    f << "[credit]\nhorizn = 3\n";
  }
  auto bad = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("data.h5") +
                         " --out " + path("labels_typo.h5") + " --config " + path("credit_typo.toml"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("credit.horizn"), std::string::npos) << bad.output;
  EXPECT_NE(bad.output.find("credit_typo.toml"), std::string::npos) << bad.output;
  EXPECT_FALSE(std::filesystem::exists(path("labels_typo.h5")));
}

TEST_F(CriticCli, PhaseProgressSourceTakesCreditFromTheCriticsHeads) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  auto r = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("data.h5") +
                       " --out " + path("labels_pp.h5") + " --source phase_progress --horizon 5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("credit from phase_progress"), std::string::npos) << r.output;
  LabelsFile labels = read_labels(path("labels_pp.h5"));
  EXPECT_EQ(labels.string_attrs.at("credit_source"), "phase_progress");
  EpisodeReader reader(path("data.h5"));
  // L_task: the mean length of the task's successes; 3 phases per task (critic_test_data.h).
  std::map<int64_t, std::pair<double, int>> lengths;
  for (const auto& e : reader.episodes()) {
    if (!e.success) continue;
    lengths[e.task_id].first += static_cast<double>(e.num_samples);
    lengths[e.task_id].second += 1;
  }
  bool some_credit_differs_from_c_hat = false;
  for (const auto& e : reader.episodes()) {
    const auto& l = labels.episodes.at(e.name);
    const double typical = lengths.at(e.task_id).first / lengths.at(e.task_id).second;
    const auto& phase = l.ints.at("phase_pred");
    const auto& progress = l.floats.at("progress_pred");
    std::vector<double> cost(phase.size());
    for (size_t t = 0; t < cost.size(); ++t) cost[t] = typical * (1.0 - (phase[t] + progress[t]) / 3.0);
    const std::vector<double> want = credit_scores(cost, e.success, 80.0, 1.0, 5);
    std::vector<double> hat(l.floats.at("cost_hat").begin(), l.floats.at("cost_hat").end());
    const std::vector<double> from_hat = credit_scores(hat, e.success, 80.0, 1.0, 5);
    for (size_t t = 0; t < want.size(); ++t) {
      ASSERT_NEAR(l.floats.at("cost_phase_progress")[t], cost[t], 1e-3) << e.name << " t " << t;
      ASSERT_NEAR(l.floats.at("credit")[t], want[t], 1e-3) << e.name << " t " << t;
      some_credit_differs_from_c_hat |= std::abs(from_hat[t] - want[t]) > 1.0;
    }
  }
  EXPECT_TRUE(some_credit_differs_from_c_hat);
}

TEST_F(CriticCli, PrivilegedProgressCreditNeedsTheStoresPrivilegedProgress) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  // The synthetic store has phases but no progress_external: one line naming it, nothing written.
  auto r = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("data.h5") +
                       " --out " + path("labels_priv.h5") + " --source privileged_progress");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_NE(r.output.find("progress_external"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists(path("labels_priv.h5")));
  auto bad = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("data.h5") +
                         " --out " + path("labels_priv.h5") + " --source oracle");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("--source"), std::string::npos) << bad.output;
}

TEST_F(CriticCli, MismatchedDataIsOneClearError) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  auto r = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("wide.h5") +
                       " --out " + path("wide_labels.h5"));
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("pace: error:"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("obs/state"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists(path("wide_labels.h5")));
  auto e = run_command(bin() + " critic eval --critic " + path("data.h5") + " --data " + path("data.h5"));
  EXPECT_EQ(e.exit_code, 1) << e.output;  // a data file is not a checkpoint
}

// Cross-fitting's flags: bad combinations are one line, exit 1, and no checkpoint written.
TEST_F(CriticCli, CrossFitFlagsRefuseBadInputWritingNothing) {
  const std::string train = bin() + " --log-level warn critic train --data " + path("data.h5") + " --out ";
  struct Case {
    std::string flags, needle;
  };
  for (const Case& c : {Case{"--cross-fit 1 --labelled " + path("data.h5"), "--cross-fit"},
                        Case{"--cross-fit 2", "--labelled"}, Case{"--labelled " + path("data.h5"), "--cross-fit"},
                        Case{"--cross-fit 2 --labelled " + path("missing.h5"), "missing.h5"}}) {
    const std::string out = path("never.pt");
    auto r = run_command(train + out + " " + c.flags);
    EXPECT_EQ(r.exit_code, 1) << c.flags << ": " << r.output;
    EXPECT_EQ(r.output.rfind("pace: error:", 0), 0u) << c.flags << ": " << r.output;
    EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << c.flags << ": " << r.output;
    EXPECT_NE(r.output.find(c.needle), std::string::npos) << c.flags << ": " << r.output;
    EXPECT_FALSE(std::filesystem::exists(out)) << c.flags;
    EXPECT_FALSE(std::filesystem::exists(path("never.folds.json"))) << c.flags;
  }
  auto r = run_command(bin() + " credit label --data " + path("data.h5") + " --out " + path("never.h5"));
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("--critic or --cross-fit"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists(path("never.h5")));
}

TEST_F(CriticCli, PlotDrawsFigureOneForAnyEpisode) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  EpisodeReader reader(path("data.h5"));
  const std::string demo = reader.episodes().at(5).name;
  auto r = run_command(bin() + " critic plot --critic " + path("critic.pt") + " --data " + path("data.h5") +
                       " --episode " + demo + " --out " + path("fig1.png"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find(demo), std::string::npos) << r.output;
  ASSERT_TRUE(std::filesystem::exists(path("fig1.png")));
  // A PNG, and nothing of gnuplot's temporaries left beside it.
  std::ifstream png(path("fig1.png"), std::ios::binary);
  char magic[8] = {};
  png.read(magic, 8);
  EXPECT_EQ(std::string(magic + 1, 3), "PNG");
  for (const auto& e : std::filesystem::directory_iterator(dir_)) {
    EXPECT_EQ(e.path().filename().string().find("fig1.png."), std::string::npos) << e.path();
  }
}

TEST_F(CriticCli, PlotOfAMissingEpisodeIsOneClearLine) {
  ASSERT_EQ(train_exit_, 0) << train_output_;
  auto r = run_command(bin() + " critic plot --critic " + path("critic.pt") + " --data " + path("data.h5") +
                       " --episode demo_999 --out " + path("missing.png"));
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_EQ(r.output.rfind("pace: error:", 0), 0u) << r.output;
  EXPECT_NE(r.output.find("demo_999"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("data.h5"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists(path("missing.png")));
}

TEST_F(CriticCli, BadOptionsAreErrors) {
  auto v =
      run_command(bin() + " critic train --data " + path("data.h5") + " --out " + path("bad.pt") + " --variant fancy");
  EXPECT_NE(v.exit_code, 0);
  EXPECT_NE(v.output.find("fancy"), std::string::npos) << v.output;
  auto t = run_command(bin() + " critic train --data " + path("data.h5") + " --out " + path("bad.pt") + " --config " +
                       path("typo.toml"));
  EXPECT_NE(t.exit_code, 0);
  EXPECT_NE(t.output.find("frame_dimm"), std::string::npos) << t.output;
  EXPECT_FALSE(std::filesystem::exists(path("bad.pt")));
}

}  // namespace
}  // namespace pace

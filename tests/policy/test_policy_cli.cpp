// `pace policy train` and `pace policy route` end to end, checkpoints, and bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "policy/policy.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;
const fs::path dir = testing_support::scratch_dir("policy_cli");
const std::string pace_bin = PACE_BINARY;

std::string path_of(const std::string& name) { return (dir / name).string(); }

// Two tasks' worth of small episodes; `state_dim` changes the observation layout.
std::string store(const std::string& name, int64_t state_dim = 5) {
  const std::string path = path_of(name);
  if (fs::exists(path)) return path;
  EpisodeWriter writer = EpisodeWriter::create(path);
  const std::vector<int64_t> lengths = {20, 24, 18};
  for (size_t i = 0; i < lengths.size(); ++i) {
    Episode e = testing_support::make_episode(lengths[i], static_cast<int64_t>(i) + 1, i != 1, 0, static_cast<int64_t>(i % 2));
    if (state_dim != 5) {
      NdArray<float> s({lengths[i], state_dim});
      for (auto& v : s.values) v = 0.5f;
      e.float_obs[kObsState] = s;
    }
    writer.add(e);
  }
  writer.commit();
  return path;
}

// Conditions cycling none / positive / negative; `wrong_length` shortens demo_1's column.
std::string labels(const std::string& name, bool wrong_length = false) {
  const std::string path = path_of(name);
  if (fs::exists(path)) return path;
  LabelsFile file;
  const std::vector<int64_t> lengths = {20, wrong_length ? 23 : 24, 18};
  for (size_t i = 0; i < lengths.size(); ++i) {
    EpisodeLabels l;
    std::vector<int16_t> c(static_cast<size_t>(lengths[i]));
    for (size_t t = 0; t < c.size(); ++t) c[t] = static_cast<int16_t>((t + i) % 3);
    l.ints["condition"] = c;
    file.episodes["demo_" + std::to_string(i)] = l;
  }
  write_labels(path, file);
  return path;
}

std::string small_config() {
  const std::string path = path_of("small.toml");
  write_text_file_atomically(path,
                             "[policy]\nsteps = 15\nbatch_size = 16\nobs_dim = 16\nvector_hidden = 16\nkey_embed = 16\n"
                             "hidden = [32]\nflow_steps = 4\n");
  return path;
}

std::string train_command(const std::string& args) {
  return pace_bin + " policy train --config " + small_config() + " " + args;
}

// One line, "pace: error: ...", and a non-zero exit.
void expect_one_error_line(const testing_support::CommandResult& r, const std::string& needle) {
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_EQ(r.output.rfind("pace: error:", 0), 0u) << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << r.output;
}

std::string sft_policy() {
  const std::string out = path_of("sft.pt");
  if (fs::exists(out)) return out;
  auto r = run_command(train_command("--data " + store("a.h5") + " --objective sft --out " + out + " --json"));
  EXPECT_EQ(r.exit_code, 0) << r.output;
  return out;
}

TEST(PolicyCli, TrainsSftAndStoresEverythingInTheCheckpoint) {
  const std::string out = sft_policy();
  ASSERT_TRUE(fs::exists(out));
  Policy p = Policy::load(out);
  EXPECT_EQ(p.config().objective, PolicyObjective::kSft);
  EXPECT_EQ(p.trained().to_string(), "none");
  EXPECT_EQ(p.objective_history(), std::vector<std::string>{"sft"});
  EXPECT_EQ(p.config().chunk_len, 10);
  EXPECT_EQ(p.config().hidden, std::vector<int64_t>{32});
  EXPECT_TRUE(p.layout().has("state"));
  EXPECT_TRUE(p.layout().has("proprio"));
  auto j = nlohmann::json::parse(p.to_json());
  EXPECT_EQ(j["action_mean"].size(), 7u);
  EXPECT_EQ(j["layout"]["keys"].size(), 2u);
  // The action statistics are those of the data.
  Dataset data = load_dataset(store("a.h5"));
  double sum0 = 0.0;
  int64_t n = 0;
  for (const auto& e : data.episodes) {
    for (int64_t t = 0; t < e.length(); ++t, ++n) sum0 += e.actions.at(t, 0);
  }
  EXPECT_NEAR(p.action_mean()[0], sum0 / n, 1e-4);
  // Same seed, same chunk; another seed, another chunk.
  const Episode& e = data.episodes[0];
  auto a = p.act(e, {0, 5}, GuidanceRule{}, 42);
  auto b = p.act(e, {0, 5}, GuidanceRule{}, 42);
  auto c = p.act(e, {0, 5}, GuidanceRule{}, 43);
  ASSERT_EQ(a.size(), 2u);
  ASSERT_EQ(a[0].size(), 70u);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  GuidanceRule positive;
  positive.kind = GuidanceKind::kPositive;
  EXPECT_THROW(p.act(e, {0}, positive, 1), Error);  // an SFT policy has no positive branch
}

// A loop's train.h5 carries the critic's obs/features beside state and proprio: by default a
// policy trained by hand reads what the loop's policy reads, so `pace policy eval` can run it.
TEST(PolicyCli, ByDefaultThePolicyReadsTheLoopPolicysKeysAndObsKeysChooses) {
  const std::string with_features = path_of("features.h5");
  {
    EpisodeWriter writer = EpisodeWriter::create(with_features);
    for (int64_t i = 0; i < 3; ++i) {
      Episode e = testing_support::make_episode(20, i + 1, i != 1, 0, i % 2);
      e.float_obs["features"] = NdArray<float>({20, 6}, 0.25f);
      writer.add(e);
    }
    writer.commit();
  }
  const std::string by_default = path_of("default_keys.pt"), chosen = path_of("chosen_keys.pt");
  auto r = run_command(train_command("--data " + with_features + " --objective sft --out " + by_default));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  Policy p = Policy::load(by_default);
  EXPECT_TRUE(p.layout().has("state"));
  EXPECT_TRUE(p.layout().has("proprio"));
  EXPECT_FALSE(p.layout().has("features"));
  r = run_command(train_command("--data " + with_features + " --objective sft --obs-keys features,proprio --out " +
                                chosen));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  Policy q = Policy::load(chosen);
  EXPECT_TRUE(q.layout().has("features"));
  EXPECT_FALSE(q.layout().has("state"));
  // A store with none of the loop policy's keys: one line naming the store and --obs-keys.
  const std::string bare = path_of("bare.h5");
  {
    EpisodeWriter writer = EpisodeWriter::create(bare);
    Episode e = testing_support::make_episode(20, 1, true);
    e.float_obs.clear();
    e.float_obs["joints"] = NdArray<float>({20, 3}, 0.1f);
    writer.add(e);
    writer.commit();
  }
  expect_one_error_line(run_command(train_command("--data " + bare + " --objective sft --out " + path_of("bare.pt"))),
                        "--obs-keys");
  EXPECT_FALSE(fs::exists(path_of("bare.pt")));
}

TEST(PolicyCli, TrainingIsDeterministicForASeed) {
  const std::string a = path_of("det_a.pt"), b = path_of("det_b.pt");
  const std::string args = "--data " + store("a.h5") + " --labels " + labels("a_labels.h5") + " --objective facd --seed 3 --out ";
  ASSERT_EQ(run_command(train_command(args + a)).exit_code, 0);
  ASSERT_EQ(run_command(train_command(args + b)).exit_code, 0);
  Dataset data = load_dataset(store("a.h5"));
  GuidanceRule rule;
  rule.kind = GuidanceKind::kFacd;
  EXPECT_EQ(Policy::load(a).act(data.episodes[1], {3}, rule, 7), Policy::load(b).act(data.episodes[1], {3}, rule, 7));
}

TEST(PolicyCli, ContinuesFromInitAndRecordsBranches) {
  const std::string out = path_of("facd.pt");
  auto r = run_command(train_command("--data " + store("a.h5") + " --labels " + labels("a_labels.h5") +
                                     " --objective facd --init " + sft_policy() + " --out " + out + " --json"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto j = nlohmann::json::parse(r.output.substr(r.output.find('{')));
  EXPECT_EQ(j["trained_branches"], "none,positive,negative");
  EXPECT_GT(j["positive_frames"].get<int64_t>(), 0);
  Policy p = Policy::load(out);
  EXPECT_EQ(p.objective_history(), (std::vector<std::string>{"sft", "facd"}));
  // The incoming policy's action statistics are kept.
  EXPECT_EQ(p.action_mean(), Policy::load(sft_policy()).action_mean());
}

TEST(PolicyCli, FacdGuidanceOnAPrcfgPolicyIsRefused) {
  const std::string out = path_of("prcfg.pt");
  auto r = run_command(train_command("--data " + store("a.h5") + " --labels " + labels("a_labels.h5") +
                                     " --objective prcfg --out " + out));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  Policy p = Policy::load(out);
  EXPECT_EQ(p.trained().to_string(), "none,positive");
  Dataset data = load_dataset(store("a.h5"));
  GuidanceRule facd;
  facd.kind = GuidanceKind::kFacd;
  EXPECT_THROW(p.act(data.episodes[0], {0}, facd, 1), Error);
  GuidanceRule positive;
  positive.kind = GuidanceKind::kPositive;
  EXPECT_NO_THROW(p.act(data.episodes[0], {0}, positive, 1));
}

TEST(PolicyCli, ObjectiveNeedingLabelsWithoutLabels) {
  const std::string out = path_of("nolabels.pt");
  auto r = run_command(train_command("--data " + store("a.h5") + " --objective prcfg --out " + out));
  expect_one_error_line(r, "needs credit labels");
  EXPECT_FALSE(fs::exists(out));
}

TEST(PolicyCli, LabelsThatDoNotMatchTheData) {
  const std::string out = path_of("mismatch.pt");
  auto r = run_command(train_command("--data " + store("a.h5") + " --labels " + labels("bad_labels.h5", true) +
                                     " --objective facd --out " + out));
  expect_one_error_line(r, "demo_1");
  EXPECT_FALSE(fs::exists(out));
}

TEST(PolicyCli, InitCheckpointWithAnotherLayout) {
  const std::string out = path_of("layout.pt");
  auto r = run_command(train_command("--data " + store("b.h5", 6) + " --objective sft --init " + sft_policy() + " --out " + out));
  expect_one_error_line(r, "state");
  EXPECT_FALSE(fs::exists(out));
}

TEST(PolicyCli, UnknownObjectiveAndConfigTypo) {
  expect_one_error_line(run_command(train_command("--data " + store("a.h5") + " --objective cfg --out " + path_of("x.pt"))),
                        "unknown policy objective");
  const std::string typo = path_of("typo.toml");
  write_text_file_atomically(typo, "[policy]\nbeta_poss = 2\n");
  expect_one_error_line(run_command(pace_bin + " policy train --config " + typo + " --data " + store("a.h5") +
                                    " --objective sft --out " + path_of("x.pt")),
                        "beta_poss");
  EXPECT_FALSE(fs::exists(path_of("x.pt")));
}

TEST(PolicyCli, RouteDecisions) {
  auto r = run_command(pace_bin + " policy route --success 0.5 --json --round 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto j = nlohmann::json::parse(r.output);
  EXPECT_EQ(j["choice"], "prcfg");
  EXPECT_EQ(j["round"], 2);
  r = run_command(pace_bin + " policy route --success 0.51");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output.rfind("facd", 0), 0u) << r.output;
  expect_one_error_line(run_command(pace_bin + " policy route --success 1.5"), "success rate");
}

}  // namespace
}  // namespace pace

// `pace policy eval` and `pace sim collect --policy` end to end through the built program:
// JSON output, determinism for a seed, recorded rollouts, and bad input as one error line.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "data/episode_store.h"
#include "rollout_test_policy.h"
#include "sim/video.h"
#include "support/run_command.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::kRolloutTask;
using testing_support::run_command;

const fs::path dir = testing_support::scratch_dir("policy_eval_cli");
const std::string pace_bin = PACE_BINARY;
const std::string task = std::to_string(kRolloutTask);

std::string path_of(const std::string& name) { return (dir / name).string(); }

// Checkpoints trained once per program: sft and prcfg on expert demos, sft on images.
struct Checkpoints {
  std::string sft, prcfg, images;
};
const Checkpoints& checkpoints() {
  static const Checkpoints c = [] {
    Dataset demos = testing_support::expert_demos(path_of("demos.h5"), 2);
    Checkpoints out{path_of("sft.pt"), path_of("prcfg.pt"), path_of("images.pt")};
    testing_support::train_tiny_policy(demos, PolicyObjective::kSft).save(out.sft);
    testing_support::train_tiny_policy(demos, PolicyObjective::kPrcfg).save(out.prcfg);
    testing_support::train_image_policy().save(out.images);
    return out;
  }();
  return c;
}

void expect_one_error_line(const testing_support::CommandResult& r, const std::string& needle) {
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_EQ(r.output.rfind("pace: error:", 0), 0u) << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << r.output;
}

std::string eval_command(const std::string& policy, const std::string& args) {
  return pace_bin + " policy eval --policy " + policy + " " + args;
}

// Only the last line: the progress bar writes to stderr, which run_command merges.
nlohmann::json last_line_json(const std::string& output) {
  std::string text = output;
  while (!text.empty() && text.back() == '\n') text.pop_back();
  const size_t nl = text.rfind('\n');
  return nlohmann::json::parse(nl == std::string::npos ? text : text.substr(nl + 1));
}

TEST(PolicyEvalCli, JsonIsCompleteAndDeterministicForASeed) {
  const auto& c = checkpoints();
  const std::string args = "--tasks " + task + " --trials 2 --seed 3 --threads 1 --json";
  auto a = run_command(eval_command(c.sft, args));
  ASSERT_EQ(a.exit_code, 0) << a.output;
  auto b = run_command(eval_command(c.sft, "--tasks " + task + " --trials 2 --seed 3 --threads 2 --json"));
  ASSERT_EQ(b.exit_code, 0) << b.output;
  nlohmann::json ja = last_line_json(a.output), jb = last_line_json(b.output);
  for (const char* key : {"success_rate", "avg_t_steps", "trials", "successes", "control_steps", "seed",
                          "first_init_state", "tasks", "policy", "objective", "guidance", "eta", "eta_plus",
                          "eta_minus"}) {
    EXPECT_TRUE(ja.contains(key)) << key << " in " << ja.dump();
  }
  EXPECT_EQ(ja.at("trials").get<int64_t>(), 2);
  EXPECT_EQ(ja.at("first_init_state").get<int64_t>(), 1000);
  EXPECT_EQ(ja.at("objective").get<std::string>(), "sft");
  EXPECT_EQ(ja.at("guidance").get<std::string>(), "none");
  const auto& t = ja.at("tasks").at(0);
  EXPECT_EQ(t.at("task_id").get<int64_t>(), kRolloutTask);
  EXPECT_EQ(t.at("success").size(), 2u);
  EXPECT_EQ(t.at("lengths").size(), 2u);
  EXPECT_EQ(t.at("init_states"), nlohmann::json({1000, 1001}));
  EXPECT_EQ(ja.at("tasks"), jb.at("tasks"));  // thread count does not change a trial
}

TEST(PolicyEvalCli, TextOutputAndRecording) {
  const auto& c = checkpoints();
  const std::string record = path_of("eval_rollouts.h5");
  auto r = run_command(eval_command(c.prcfg, "--tasks " + task + " --trials 1 --guidance prcfg --eta 1.5 --record " +
                                                 record));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("overall: SR"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("guidance prcfg"), std::string::npos) << r.output;
  Dataset d = load_dataset(record);
  ASSERT_EQ(d.episodes.size(), 1u);
  EXPECT_EQ(d.episodes[0].info.source, EpisodeSource::kRollout);
  EXPECT_EQ(d.episodes[0].info.init_state, 1000);
}

TEST(PolicyEvalCli, DefaultGuidanceFollowsTheObjective) {
  // The PR-CFG checkpoint stores guidance "none" (its training config's); unless --guidance
  // says otherwise it is sampled with eq (15), as the loop evaluates it, and says so.
  const auto& c = checkpoints();
  auto j = run_command(eval_command(c.prcfg, "--tasks " + task + " --trials 1 --json"));
  ASSERT_EQ(j.exit_code, 0) << j.output;
  EXPECT_EQ(last_line_json(j.output).at("guidance").get<std::string>(), "prcfg");
  auto t = run_command(eval_command(c.prcfg, "--tasks " + task + " --trials 1"));
  ASSERT_EQ(t.exit_code, 0) << t.output;
  EXPECT_NE(t.output.find("guidance prcfg (eta 1)"), std::string::npos) << t.output;
  auto none = run_command(eval_command(c.prcfg, "--tasks " + task + " --trials 1 --guidance none --json"));
  ASSERT_EQ(none.exit_code, 0) << none.output;
  EXPECT_EQ(last_line_json(none.output).at("guidance").get<std::string>(), "none");
  auto collect = run_command(pace_bin + " sim collect --policy " + c.prcfg + " --tasks " + task +
                             " --episodes 1 --out " + path_of("collect_default_guidance.h5"));
  ASSERT_EQ(collect.exit_code, 0) << collect.output;
  EXPECT_NE(collect.output.find("guidance prcfg (eta 1)"), std::string::npos) << collect.output;
}

TEST(PolicyEvalCli, SimCollectRecordsPolicyRollouts) {
  const auto& c = checkpoints();
  const std::string out = path_of("collected.h5");
  auto r = run_command(pace_bin + " sim collect --policy " + c.sft + " --tasks " + task +
                       " --episodes 2 --seed 9 --round 2 --first-init-state 1000 --out " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  Dataset d = load_dataset(out);
  ASSERT_EQ(d.episodes.size(), 2u);
  for (const Episode& e : d.episodes) {
    EXPECT_EQ(e.info.source, EpisodeSource::kRollout);
    EXPECT_EQ(e.info.round, 2);
    EXPECT_EQ(e.info.task_id, kRolloutTask);
    // Outcome from the success predicate: a failure runs to the step limit, a success stops early.
    if (!e.info.success) {
      EXPECT_EQ(e.length(), e.info.step_limit);
    }
  }
  // The same rollouts as `policy eval` with the same seed and states (same factory, same seeds).
  auto j = run_command(eval_command(c.sft, "--tasks " + task + " --trials 2 --seed 9 --json"));
  ASSERT_EQ(j.exit_code, 0) << j.output;
  nlohmann::json lengths = last_line_json(j.output).at("tasks").at(0).at("lengths");
  EXPECT_EQ(lengths.at(0).get<int64_t>(), d.episodes[0].length());
  EXPECT_EQ(lengths.at(1).get<int64_t>(), d.episodes[1].length());
  // The expert path is unchanged.
  r = run_command(pace_bin + " sim collect --policy expert --tasks " + task + " --episodes 1 --out " +
                  path_of("expert.h5"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(load_dataset(path_of("expert.h5")).episodes.at(0).info.source, EpisodeSource::kDemo);
}

TEST(PolicyEvalCli, BadInputIsOneErrorLine) {
  const auto& c = checkpoints();
  const std::string base = "--tasks " + task + " --trials 1";
  expect_one_error_line(run_command(eval_command(c.sft, base + " --guidance facd")), "guidance 'facd'");
  expect_one_error_line(run_command(eval_command(c.prcfg, base + " --guidance facd")), "trained with {none,positive}");
  expect_one_error_line(run_command(eval_command(c.sft, base + " --guidance prcfg")), c.sft);
  expect_one_error_line(run_command(eval_command(c.sft, "--tasks 99 --trials 1")), "unknown task");
  expect_one_error_line(run_command(eval_command(c.images, base + " --obs state")), "--obs rgb");
  expect_one_error_line(run_command(eval_command(c.sft, base + " --guidance sideways")), "unknown guidance");
  expect_one_error_line(run_command(eval_command(c.sft, "--tasks " + task + " --trials 0")), "--trials");
  expect_one_error_line(run_command(eval_command(path_of("missing.pt"), base)), "missing.pt");
  // The same checks guard `sim collect --policy`, and nothing is written.
  const std::string out = path_of("never.h5");
  expect_one_error_line(run_command(pace_bin + " sim collect --policy " + c.prcfg + " --guidance facd --tasks " + task +
                                    " --episodes 1 --out " + out),
                        "guidance 'facd'");
  expect_one_error_line(run_command(pace_bin + " sim collect --policy " + c.images + " --obs state --tasks " + task +
                                    " --episodes 1 --out " + out),
                        "--obs rgb");
  EXPECT_FALSE(fs::exists(out));
  expect_one_error_line(run_command(pace_bin + " sim collect --policy expert --guidance prcfg --tasks " + task +
                                    " --episodes 1 --out " + out),
                        "--guidance");
}

TEST(PolicyEvalCli, VideoPerEpisodeDecodesToItsFrames) {
  const auto& c = checkpoints();
  const fs::path videos = dir / "videos";
  auto r = run_command(eval_command(c.sft, "--tasks " + task + " --trials 2 --seed 3 --threads 1 --json --video " +
                                               videos.string() + " --video-size 16"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json j = last_line_json(r.output);
  const nlohmann::json& lengths = j.at("tasks").at(0).at("lengths");
  ASSERT_EQ(j.at("videos").size(), 2u) << j.dump();  // --video-which all: one per trial
  for (size_t i = 0; i < 2; ++i) {
    const nlohmann::json& v = j.at("videos").at(i);
    const sim::VideoInfo info = sim::probe_video(v.at("video").get<std::string>());
    // One frame per control step, plus the picture after the last action.
    EXPECT_EQ(info.frames, lengths.at(i).get<int64_t>() + 1) << v.dump();
    EXPECT_EQ(info.width, 32);  // two 16-pixel cameras side by side
    EXPECT_EQ(v.at("success").get<bool>(), j.at("tasks").at(0).at("success").at(i).get<int>() == 1);
    EXPECT_TRUE(fs::exists(v.at("contact_sheet").get<std::string>()));
  }
  // `sim collect --video` films the same way: one expert episode, one video.
  const fs::path collected = dir / "collect_videos";
  r = run_command(pace_bin + " sim collect --policy expert --tasks " + task + " --episodes 1 --out " +
                  path_of("filmed.h5") + " --video " + collected.string() + " --video-size 16");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Dataset d = load_dataset(path_of("filmed.h5"));
  size_t mp4 = 0;
  for (const auto& e : fs::directory_iterator(collected)) {
    if (e.path().extension() != ".mp4") continue;
    ++mp4;
    EXPECT_EQ(sim::probe_video(e.path().string()).frames, d.episodes.at(0).length() + 1);
  }
  EXPECT_EQ(mp4, 1u);
}

TEST(PolicyEvalCli, BadVideoFlagsAreOneErrorLineBeforeAnyRollout) {
  const auto& c = checkpoints();
  const std::string base = "--tasks " + task + " --trials 1";
  expect_one_error_line(run_command(eval_command(c.sft, base + " --video " + path_of("v1") + " --video-size 15")),
                        "--video-size");
  expect_one_error_line(run_command(eval_command(c.sft, base + " --video " + path_of("v2") + " --video-which some")),
                        "--video-which");
  expect_one_error_line(run_command(eval_command(c.sft, base + " --critic " + path_of("c.pt"))), "--video");
  EXPECT_FALSE(fs::exists(path_of("v1")));
  EXPECT_FALSE(fs::exists(path_of("v2")));
}

TEST(PolicyEvalCli, HelpHasAnExample) {
  auto r = run_command(pace_bin + " policy eval --help");
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.output.find("Example: pace policy eval"), std::string::npos) << r.output;
  r = run_command(pace_bin + " sim collect --help");
  EXPECT_NE(r.output.find("--policy policy.pt"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace pace

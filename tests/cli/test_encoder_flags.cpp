// --encoder: a critic (`pace credit eval`) or a policy (`pace policy eval`, `pace sim collect
// --policy`) that reads the frozen encoder's obs/features runs where the features are not
// stored: the credit eval on a store with camera frames gives what it gives on the store with
// `pace data features` applied; a policy gets the features of the rendered camera each replan.
// Without the encoder each is refused in one line.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "core/atomic_file.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;
const std::string pace_bin = PACE_BINARY;

TEST(EncoderFlags, CriticAndPolicyThatReadFeaturesRunWithTheEncoder) {
  const fs::path dir = testing_support::scratch_dir("credit_eval_encoder");
  auto in = [&](const std::string& name) { return (dir / name).string(); };
  auto ok = [](const testing_support::CommandResult& r) { return r.exit_code == 0; };
  write_text_file_atomically(in("critic.toml"),
                             "[critic]\nobs_keys = [\"features\"]\nstage1_epochs = 1\nstage2_epochs = 1\n"
                             "frame_dim = 16\nmotion_dim = 16\nhidden_dim = 16\nbase_hidden = 16\n"
                             "correction_hidden = 16\n");
  write_text_file_atomically(in("policy.toml"),
                             "[policy]\nsteps = 10\nbatch_size = 16\nobs_dim = 16\nvector_hidden = 16\n"
                             "key_embed = 16\nhidden = [32]\nflow_steps = 2\n");
  write_text_file_atomically(in("features.toml"), "[features]\nfeature_dim = 4\nchannels = 4\nsteps = 5\n");
  const std::string raw = in("raw.h5"), featured = in("featured.h5");
  auto r = run_command(pace_bin + " --log-level warn sim collect --tasks 0 --episodes 4 --policy expert --noise 0.3 "
                       "--obs state+rgb --image-size 16 --out " + raw);
  ASSERT_TRUE(ok(r)) << r.output;
  r = run_command(pace_bin + " --log-level warn encoder train --data " + raw + " --config " + in("features.toml") +
                  " --out " + in("encoder.pt"));
  ASSERT_TRUE(ok(r)) << r.output;
  r = run_command(pace_bin + " --log-level warn data features --encoder " + in("encoder.pt") + " --data " + raw +
                  " --out " + featured);
  ASSERT_TRUE(ok(r)) << r.output;
  r = run_command(pace_bin + " --log-level warn critic train --data " + featured + " --config " + in("critic.toml") +
                  " --out " + in("critic.pt"));
  ASSERT_TRUE(ok(r)) << r.output;
  r = run_command(pace_bin + " --log-level warn policy train --data " + raw + " --objective sft --config " +
                  in("policy.toml") + " --out " + in("policy.pt"));
  ASSERT_TRUE(ok(r)) << r.output;

  // A policy that reads the features (and proprioception), rolled out with them computed on the fly.
  r = run_command(pace_bin + " --log-level warn policy train --data " + featured + " --obs-keys features,proprio " +
                  "--objective sft --config " + in("policy.toml") + " --out " + in("features_policy.pt"));
  ASSERT_TRUE(ok(r)) << r.output;
  const std::string policy_eval = pace_bin + " --log-level warn policy eval --policy " + in("features_policy.pt") +
                                  " --tasks 0 --trials 2 --json";
  const auto refused = run_command(policy_eval);
  EXPECT_EQ(refused.exit_code, 1) << refused.output;
  EXPECT_NE(refused.output.find("obs/features"), std::string::npos) << refused.output;
  EXPECT_NE(refused.output.find("--encoder"), std::string::npos) << refused.output;
  const auto evaluated = run_command(policy_eval + " --encoder " + in("encoder.pt") + " --record " + in("rollouts.h5"));
  ASSERT_TRUE(ok(evaluated)) << evaluated.output;
  // Both trials ran to their end and were recorded.
  r = run_command(pace_bin + " --log-level warn data inspect --json " + in("rollouts.h5"));
  ASSERT_TRUE(ok(r)) << r.output;
  EXPECT_EQ(nlohmann::json::parse(r.output.substr(r.output.find('{'))).at("episodes").get<int>(), 2) << r.output;
  r = run_command(pace_bin + " --log-level warn sim collect --tasks 0 --episodes 2 --policy expert --encoder " +
                  in("encoder.pt") + " --out " + in("never.h5"));
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_FALSE(fs::exists(in("never.h5")));

  const std::string eval = pace_bin + " --log-level warn credit eval --critic " + in("critic.pt") + " --policy " +
                           in("policy.pt") + " --frames-per-episode 1 --rollouts 2 --data ";
  auto temporary_stores = [] {
    std::set<std::string> names;
    for (const auto& entry : fs::directory_iterator(fs::temp_directory_path())) {
      const std::string name = entry.path().filename().string();
      if (name.rfind("pace-credit-eval-features-", 0) == 0) names.insert(name);
    }
    return names;
  };
  const std::set<std::string> before = temporary_stores();
  const auto without = run_command(eval + raw);
  EXPECT_NE(without.exit_code, 0) << without.output;
  EXPECT_NE(without.output.find("pace: error: " + raw), std::string::npos) << without.output;
  EXPECT_NE(without.output.find("features"), std::string::npos) << without.output;

  const auto with_encoder = run_command(eval + raw + " --encoder " + in("encoder.pt") + " --out " + in("a.json"));
  ASSERT_TRUE(ok(with_encoder)) << with_encoder.output;
  const auto on_features = run_command(eval + featured + " --out " + in("b.json"));
  ASSERT_TRUE(ok(on_features)) << on_features.output;
  nlohmann::json a = nlohmann::json::parse(read_text_file(in("a.json")));
  nlohmann::json b = nlohmann::json::parse(read_text_file(in("b.json")));
  EXPECT_EQ(a.at("data").get<std::string>(), raw);
  EXPECT_EQ(a.at("overall").at("frames").get<int>(), 4);
  a.erase("data");
  b.erase("data");
  EXPECT_EQ(a, b) << "the encoder's features on the fly and `pace data features` disagree";
  // No temporary store is left behind.
  EXPECT_EQ(temporary_stores(), before);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace pace

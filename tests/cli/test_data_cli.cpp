// `pace data ...` end to end through the real program.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "data/episode_store.h"
#include "data/hdf5_io.h"
#include "data/labels_store.h"
#include "support/run_command.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;
const fs::path dir = testing_support::scratch_dir("data_cli");
const std::string pace_bin = PACE_BINARY;

std::string good_store() {
  const std::string path = (dir / "good.h5").string();
  if (fs::exists(path)) return path;
  EpisodeWriter writer = EpisodeWriter::create(path);
  writer.add(testing_support::make_episode(10, 1, true));
  writer.add(testing_support::make_episode(14, 2, false));
  writer.commit();
  return path;
}

TEST(DataCli, InspectJson) {
  auto r = run_command(pace_bin + " data inspect --json " + good_store());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto j = nlohmann::json::parse(r.output);
  EXPECT_EQ(j["episodes"], 2);
  EXPECT_EQ(j["frames"], 24);
  EXPECT_DOUBLE_EQ(j["tasks"][0]["success_rate"].get<double>(), 0.5);
}

TEST(DataCli, ValidateGoodAndBad) {
  auto ok = run_command(pace_bin + " data validate " + good_store());
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(ok.output.find("ok (2 episodes, 24 frames)"), std::string::npos);
  const std::string bad = (dir / "bad.h5").string();
  fs::copy_file(good_store(), bad, fs::copy_options::overwrite_existing);
  {
    H5::H5File file(bad, H5F_ACC_RDWR);
    H5::Group demo = file.openGroup("data/demo_1");
    hdf5::write_int_attr(demo, "num_samples", 0);
  }
  auto r = run_command(pace_bin + " data validate " + bad);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find(bad + ":demo_1:num_samples: zero-length episode"), std::string::npos) << r.output;
}

TEST(DataCli, TargetsWritesALabelsFile) {
  const std::string out = (dir / "targets.h5").string();
  auto r = run_command(pace_bin + " data targets " + good_store() + " --out " + out + " --c-fail 50 --gamma 1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  LabelsFile labels = read_labels(out);
  EXPECT_FLOAT_EQ(labels.episodes.at("demo_1").floats.at("cost_target").front(), 14.0f + 50.0f);
  EXPECT_FLOAT_EQ(labels.episodes.at("demo_0").floats.at("cost_target").back(), 1.0f);
}

TEST(DataCli, BadInputIsOneLineAndNoOutput) {
  const std::string out = (dir / "never.h5").string();
  auto missing = run_command(pace_bin + " data targets /no/such.h5 --out " + out);
  EXPECT_EQ(missing.exit_code, 1);
  EXPECT_EQ(missing.output, "pace: error: /no/such.h5: no such file\n");
  auto gamma = run_command(pace_bin + " data targets " + good_store() + " --out " + out + " --gamma 2");
  EXPECT_EQ(gamma.exit_code, 1);
  EXPECT_NE(gamma.output.find("gamma must be in (0, 1]"), std::string::npos) << gamma.output;
  auto format = run_command(pace_bin + " data import " + good_store() + " --format rlds --out " + out);
  EXPECT_EQ(format.exit_code, 1);
  EXPECT_NE(format.output.find("unknown import format 'rlds'"), std::string::npos);
  EXPECT_FALSE(fs::exists(out));
  auto help = run_command(pace_bin + " data import --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.output.find("Example:"), std::string::npos);
}

}  // namespace
}  // namespace pace

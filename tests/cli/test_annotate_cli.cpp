// `pace data annotate` from a boundaries file, and README's walkthrough on a LIBERO-layout file:
// import, annotate from a CSV, `pace critic train --variant full`, `pace credit label`, and the
// labels re-keyed by the user's own demo names (scripts/labels_by_origin.py).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "support/libero_file.h"
#include "support/run_command.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;

class AnnotateCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pace_annotate_cli_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    // Two tasks, one file each, as LIBERO ships them: 3 phases, 4 demos of 30-33 frames.
    testing_support::write_libero_demo_file(path("KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5"),
                                            "KITCHEN_SCENE3_turn_on_the_stove",
                                            "turn on the stove and put the pot on it", 4, 30, 3);
    testing_support::write_libero_demo_file(path("LIVING_ROOM_SCENE2_put_both_demo.hdf5"),
                                            "LIVING_ROOM_SCENE2_put_both", "put both boxes in the basket", 4, 30, 3);
    auto r = run_command(bin() + " data import " + path("KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5") + " " +
                         path("LIVING_ROOM_SCENE2_put_both_demo.hdf5") + " --format libero --step-limit 60 --out " +
                         path("libero.h5"));
    import_output_ = r.output;
    import_exit_ = r.exit_code;
    // Boundaries at a third and two thirds of each demo, as a person would mark them.
    std::string csv = "episode,phase,first_frame,final_progress\n";
    for (int i = 0; i < 8; ++i) {
      const int64_t T = 30 + i % 4;
      csv += "demo_" + std::to_string(i) + ",0,0,\n";
      csv += "demo_" + std::to_string(i) + ",1," + std::to_string(T / 3) + ",\n";
      csv += "demo_" + std::to_string(i) + ",2," + std::to_string(2 * T / 3) + ",\n";
    }
    write_text_file_atomically(path("boundaries.csv"), csv);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  static std::string path(const std::string& name) { return (dir_ / name).string(); }
  static std::string bin() { return PACE_BINARY; }

  static fs::path dir_;
  static std::string import_output_;
  static int import_exit_;
};
fs::path AnnotateCli::dir_;
std::string AnnotateCli::import_output_;
int AnnotateCli::import_exit_ = -1;

TEST_F(AnnotateCli, BadBoundariesAreOneLineExitOneAndNoStore) {
  ASSERT_EQ(import_exit_, 0) << import_output_;
  const std::string out = path("never.h5");
  write_text_file_atomically(path("unknown.csv"), "episode,phase,first_frame\ndemo_0,0,0\ndemo_42,0,0\n");
  auto unknown = run_command(bin() + " data annotate " + path("libero.h5") + " --boundaries " + path("unknown.csv") +
                             " --out " + out);
  EXPECT_EQ(unknown.exit_code, 1);
  EXPECT_EQ(unknown.output,
            "pace: error: " + path("unknown.csv") + ":demo_42:row 3: no such episode in " + path("libero.h5") +
                " (its names: demo_0..demo_7, or as imported, e.g. KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5:demo_0; "
                "`pace data inspect " + path("libero.h5") + " --episodes` lists them)\n");
  write_text_file_atomically(path("late.json"),
                             R"({"episodes": [{"episode": "demo_1", "first_frames": [0, 12, 31]}]})");
  auto late = run_command(bin() + " data annotate " + path("libero.h5") + " --boundaries " + path("late.json") +
                          " --out " + out);
  EXPECT_EQ(late.exit_code, 1);
  EXPECT_EQ(late.output, "pace: error: " + path("late.json") +
                             ":demo_1:episodes[0].first_frames[2]: phase 2 starts at frame 31, past the end of the "
                             "episode (31 frames)\n");
  auto no_file = run_command(bin() + " data annotate " + path("libero.h5") + " --out " + out);
  EXPECT_EQ(no_file.exit_code, 1);
  EXPECT_EQ(no_file.output, "pace: error: --boundaries: needs --boundaries FILE (or --serve)\n");
  EXPECT_FALSE(fs::exists(out));
  auto help = run_command(bin() + " data annotate --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.output.find("Example: pace data annotate libero10.h5 --boundaries"), std::string::npos);
}

TEST_F(AnnotateCli, WalkthroughFromLiberoFilesToLabelsUnderTheUsersDemoNames) {
  ASSERT_EQ(import_exit_, 0) << import_output_;
  auto before = run_command(bin() + " data inspect " + path("libero.h5"));
  EXPECT_NE(before.output.find("phase coverage 0.0%"), std::string::npos) << before.output;
  // Without phase labels only the raw critic can be trained.
  auto refused =
      run_command(bin() + " critic train --data " + path("libero.h5") + " --variant full --out " + path("never.pt"));
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE(refused.output.find("needs phase labels"), std::string::npos) << refused.output;

  auto annotate = run_command(bin() + " data annotate " + path("libero.h5") + " --boundaries " +
                              path("boundaries.csv") + " --out " + path("annotated.h5"));
  ASSERT_EQ(annotate.exit_code, 0) << annotate.output;
  EXPECT_EQ(annotate.output,
            "annotated 8 of 8 episodes (task 0: 3 phases, task 1: 3 phases) into " + path("annotated.h5") + "\n");
  auto validate = run_command(bin() + " data validate " + path("annotated.h5"));
  EXPECT_EQ(validate.exit_code, 0) << validate.output;
  auto after = run_command(bin() + " data inspect " + path("annotated.h5"));
  EXPECT_NE(after.output.find("phase coverage 100.0%, progress coverage 100.0%"), std::string::npos) << after.output;

  // The critic of the paper on the annotated demos (tiny: seconds), then credit labels.
  write_text_file_atomically(
      path("tiny.toml"),
      "[critic]\nobs_keys = [\"state\"]\nframe_dim = 16\nvector_hidden = 16\nkey_embed = 16\nwindow_radius = 3\n"
      "temporal_layers = 1\ntemporal_heads = 2\ntemporal_ff = 32\nmotion_dim = 16\nhidden_dim = 16\n"
      "base_hidden = 32\ncorrection_hidden = 16\nnum_bins = 51\nstage1_epochs = 2\nstage2_epochs = 1\n"
      // Demonstrations only: without this every frame would be positive (protection).
      "[credit]\ndemos_positive = false\n");
  auto train = run_command(bin() + " critic train --data " + path("annotated.h5") + " --variant full --config " +
                           path("tiny.toml") + " --out " + path("critic.pt"));
  ASSERT_EQ(train.exit_code, 0) << train.output;
  auto label = run_command(bin() + " credit label --critic " + path("critic.pt") + " --data " + path("annotated.h5") +
                           " --out " + path("labels.h5") + " --config " + path("tiny.toml"));
  ASSERT_EQ(label.exit_code, 0) << label.output;

  // Labels are keyed by the store's names; the store says where each came from.
  LabelsFile labels = read_labels(path("labels.h5"));
  EpisodeReader store(path("annotated.h5"));
  ASSERT_EQ(labels.episodes.size(), 8u);
  for (const auto& info : store.episodes()) {
    const int index = std::stoi(info.name.substr(5));
    EXPECT_EQ(info.origin_file,
              index < 4 ? "KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5" : "LIVING_ROOM_SCENE2_put_both_demo.hdf5");
    EXPECT_EQ(info.origin_demo, "demo_" + std::to_string(index % 4));
    EXPECT_EQ(labels.episodes.at(info.name).length(), info.num_samples);
    EXPECT_EQ(labels.episodes.at(info.name).ints.count("condition"), 1u);
  }
  int64_t positive = 0, negative = 0;
  for (const auto& [name, columns] : labels.episodes) {
    for (int16_t c : columns.ints.at("condition")) {
      positive += c == 1;
      negative += c == 2;
    }
  }
  EXPECT_GT(positive, 0);
  EXPECT_GT(negative, 0);

  // README's re-keying script, where Python has h5py.
  if (run_command("/usr/bin/python3 -c 'import h5py'").exit_code != 0) {
    GTEST_SKIP() << "python3 with h5py missing: scripts/labels_by_origin.py not run";
  }
  auto rekey = run_command("/usr/bin/python3 " + std::string(PACE_SOURCE_DIR) + "/scripts/labels_by_origin.py " +
                           path("annotated.h5") + " " + path("labels.h5") + " " + path("by_origin.h5"));
  ASSERT_EQ(rekey.exit_code, 0) << rekey.output;
  H5::H5File by_origin(path("by_origin.h5"), H5F_ACC_RDONLY);
  H5::Group demo = by_origin.openGroup("LIVING_ROOM_SCENE2_put_both_demo.hdf5/demo_2");
  EXPECT_EQ(hdf5::read_string_attr(demo, "pace_demo").value_or(""), "demo_6");
  EXPECT_EQ(hdf5::read_float_vector(demo, "credit"), labels.episodes.at("demo_6").floats.at("credit"));
}

}  // namespace
}  // namespace pace

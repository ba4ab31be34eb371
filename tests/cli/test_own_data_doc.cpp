// docs/own-data.md, as written: its `sh` and `python` fenced blocks are taken from the page
// (not copied here) and run in order as one bash script, with `pace` on the PATH, on the
// example that the page's first block generates (scripts/own_data_example.py: a LIBERO-layout
// demo file and a rollout file with successes and failures). Then the results are checked:
// the store's outcomes and origins against the page's outcomes file, every exported row
// against the source file's actions, the page's quoted refusal for a rollout file without
// outcomes, and the export's refusal of a source whose frame count changed.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/atomic_file.h"
#include "core/csv.h"
#include "data/episode_store.h"
#include "data/hdf5_io.h"
#include "support/run_command.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
using testing_support::run_command;

struct Block {
  std::string language;
  std::string text;
};

// Fenced blocks (```lang ... ```) of a Markdown page, in order.
std::vector<Block> fenced_blocks(const std::string& markdown) {
  std::vector<Block> blocks;
  std::istringstream in(markdown);
  std::string line;
  bool inside = false;
  Block current;
  while (std::getline(in, line)) {
    if (line.rfind("```", 0) == 0) {
      if (!inside) {
        current = Block{trim_blanks(line.substr(3)), ""};
      } else {
        blocks.push_back(current);
      }
      inside = !inside;
      continue;
    }
    if (inside) current.text += line + "\n";
  }
  return blocks;
}

std::vector<std::map<std::string, std::string>> read_csv_table(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::vector<std::string> header;
  std::vector<std::map<std::string, std::string>> rows;
  while (std::getline(in, line)) {
    auto cells = split_csv_line(line);
    if (header.empty()) {
      header = cells;
      continue;
    }
    std::map<std::string, std::string> row;
    for (size_t i = 0; i < header.size() && i < cells.size(); ++i) row[header[i]] = cells[i];
    rows.push_back(std::move(row));
  }
  return rows;
}

std::vector<double> read_double_matrix(const H5::Group& g, const std::string& name, int64_t* rows) {
  H5::DataSet ds = g.openDataSet(name);
  auto shape = hdf5::dataset_shape(ds);
  *rows = shape[0];
  std::vector<double> values(static_cast<size_t>(shape[0] * shape[1]));
  ds.read(values.data(), H5::PredType::NATIVE_DOUBLE);
  return values;
}

class OwnDataDoc : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (run_command("/usr/bin/python3 -c 'import h5py, numpy'").exit_code != 0) return;
    python_ok_ = true;
    root_ = fs::temp_directory_path() / ("pace_own_data_doc_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_ / "bin");
    // A scratch folder inside a checkout, as the page says: ../scripts and ../configs resolve.
    fs::create_symlink(fs::path(PACE_SOURCE_DIR) / "scripts", root_ / "scripts");
    fs::create_symlink(fs::path(PACE_SOURCE_DIR) / "configs", root_ / "configs");
    fs::create_symlink(PACE_BINARY, root_ / "bin" / "pace");
    page_ = read_text_file(std::string(PACE_SOURCE_DIR) + "/docs/own-data.md");
    std::string script = "set -euo pipefail\n";
    for (const Block& b : fenced_blocks(page_)) {
      if (b.language == "sh") {
        script += b.text;
        ++sh_blocks_;
      } else if (b.language == "python") {
        script += "python3 - <<'PACE_DOC_PYTHON'\n" + b.text + "PACE_DOC_PYTHON\n";
        ++python_blocks_;
      }
    }
    write_text_file_atomically((root_ / "page.sh").string(), script);
    run_ = run_command("cd " + root_.string() + " && PATH=" + (root_ / "bin").string() +
                       ":/usr/bin:/bin bash page.sh");
    dir_ = root_ / "own-data-example";
  }
  static void TearDownTestSuite() {
    if (!root_.empty()) fs::remove_all(root_);
  }
  void SetUp() override {
    if (!python_ok_) GTEST_SKIP() << "/usr/bin/python3 with h5py and numpy missing (Debian: python3-h5py)";
    ASSERT_EQ(run_.exit_code, 0) << run_.output;
  }
  static std::string path(const std::string& name) { return (dir_ / name).string(); }
  static std::string pace_in_dir(const std::string& args) {
    return "cd " + dir_.string() + " && " + std::string(PACE_BINARY) + " " + args;
  }

  static bool python_ok_;
  static fs::path root_, dir_;
  static std::string page_;
  static int sh_blocks_, python_blocks_;
  static testing_support::CommandResult run_;
};
bool OwnDataDoc::python_ok_ = false;
fs::path OwnDataDoc::root_, OwnDataDoc::dir_;
std::string OwnDataDoc::page_;
int OwnDataDoc::sh_blocks_ = 0, OwnDataDoc::python_blocks_ = 0;
testing_support::CommandResult OwnDataDoc::run_;

TEST_F(OwnDataDoc, EveryCommandOfThePageRuns) {
  // The page's steps are all there: nothing was silently left out of the run.
  EXPECT_GE(sh_blocks_, 8);
  EXPECT_EQ(python_blocks_, 1);
  for (const char* step : {"pace data import", "--source rollout", "--outcomes", "pace data inspect", "--episodes",
                           "pace data annotate", "pace critic train", "pace credit label", "pace credit export"}) {
    EXPECT_NE(page_.find(step), std::string::npos) << step;
  }
  EXPECT_NE(run_.output.find("imported 6 demos (363 frames"), std::string::npos) << run_.output;
  EXPECT_NE(run_.output.find("imported 8 rollouts (599 frames, 1 task; 4 successes, 4 failures) appended to store.h5"),
            std::string::npos)
      << run_.output;
  EXPECT_NE(run_.output.find("annotated 14 of 14 episodes"), std::string::npos) << run_.output;
  EXPECT_NE(run_.output.find("exported 962 frames of 14 episodes (2 source files checked"), std::string::npos)
      << run_.output;
  EXPECT_NE(run_.output.find("frames none/positive/negative:"), std::string::npos) << run_.output;
}

TEST_F(OwnDataDoc, TheStoreHasEachEpisodesOutcomeSourceAndOrigin) {
  // The page's own outcomes file is the truth for the rollouts.
  std::map<std::string, bool> outcome;
  for (const auto& row : read_csv_table(path("outcomes.csv"))) outcome[row.at("episode")] = row.at("success") == "1";
  ASSERT_EQ(outcome.size(), 8u);
  EpisodeReader store(path("annotated.h5"));
  ASSERT_EQ(store.episodes().size(), 14u);
  int rollouts = 0;
  for (const auto& info : store.episodes()) {
    if (info.origin_file == "bowl_on_plate_demo.hdf5") {
      EXPECT_EQ(info.source, EpisodeSource::kDemo) << info.name;
      EXPECT_TRUE(info.success) << info.name;
      EXPECT_EQ(info.round, 0);
    } else {
      ASSERT_EQ(info.origin_file, "bowl_on_plate_rollouts_round1.hdf5") << info.name;
      EXPECT_EQ(info.source, EpisodeSource::kRollout) << info.name;
      EXPECT_EQ(info.success, outcome.at(info.origin_demo)) << info.name;
      EXPECT_EQ(info.round, 1);
      ++rollouts;
    }
    EXPECT_EQ(info.num_phases, 3);
  }
  EXPECT_EQ(rollouts, 8);
  auto inspect = run_command(pace_in_dir("data inspect annotated.h5 --episodes --json"));
  ASSERT_EQ(inspect.exit_code, 0) << inspect.output;
  auto j = nlohmann::json::parse(inspect.output);
  ASSERT_EQ(j["episodes_list"].size(), 14u);
  EXPECT_EQ(j["episodes_list"][7]["origin"], "bowl_on_plate_rollouts_round1.hdf5:demo_1");
  EXPECT_EQ(j["episodes_list"][7]["success"], false);
  EXPECT_EQ(j["episodes_list"][7]["frames_with_phase"], 90);
}

TEST_F(OwnDataDoc, EveryExportedRowIsTheSourceFrameItNames) {
  const auto rows = read_csv_table(path("labels.csv"));
  ASSERT_EQ(rows.size(), 962u);
  EpisodeReader store(path("annotated.h5"));
  std::map<std::string, Episode> episodes;
  for (const auto& info : store.episodes()) episodes[info.name] = store.read(info.name, ReadOptions{false, {"state"}});
  // The source files' actions, read independently of the importer.
  std::map<std::string, std::pair<int64_t, std::vector<double>>> source_actions;  // FILE:DEMO -> rows, values
  for (const char* file : {"bowl_on_plate_demo.hdf5", "bowl_on_plate_rollouts_round1.hdf5"}) {
    H5::H5File h5(path(file), H5F_ACC_RDONLY);
    H5::Group data = h5.openGroup("data");
    for (const auto& demo : hdf5::child_names(data)) {
      int64_t n = 0;
      auto values = read_double_matrix(data.openGroup(demo), "actions", &n);
      source_actions[std::string(file) + ":" + demo] = {n, std::move(values)};
    }
  }
  std::map<std::string, int64_t> frames_seen;
  int64_t index = 0;
  for (const auto& row : rows) {
    const std::string key = row.at("source_file") + ":" + row.at("source_demo");
    ASSERT_TRUE(source_actions.count(key)) << key;
    const auto& [n, values] = source_actions.at(key);
    const int64_t frame = std::stoll(row.at("frame"));
    ASSERT_LT(frame, n) << key;
    EXPECT_EQ(frame, frames_seen[key]++) << key;  // every frame once, in order
    EXPECT_EQ(std::stoll(row.at("index")), index++);
    const Episode& e = episodes.at(row.at("episode"));
    EXPECT_EQ(e.info.origin_file + ":" + e.info.origin_demo, key);
    for (int j = 0; j < 7; ++j) {
      EXPECT_EQ(e.actions.at(frame, j), static_cast<float>(values[static_cast<size_t>(frame * 7 + j)]))
          << key << " frame " << frame;
    }
    const int condition = std::stoi(row.at("condition"));
    EXPECT_TRUE(condition >= 0 && condition <= 2);
    EXPECT_EQ(row.at("success"), e.info.success ? "1" : "0");
  }
  for (const auto& [key, value] : source_actions) EXPECT_EQ(frames_seen[key], value.first) << key;

  // The JSON lines say the same, row for row.
  std::ifstream jsonl(path("labels.jsonl"));
  std::string line;
  size_t i = 0;
  while (std::getline(jsonl, line)) {
    auto j = nlohmann::json::parse(line);
    ASSERT_LT(i, rows.size());
    EXPECT_EQ(j["source_demo"].get<std::string>(), rows[i].at("source_demo"));
    EXPECT_EQ(j["frame"].get<int64_t>(), std::stoll(rows[i].at("frame")));
    EXPECT_EQ(j["condition"].get<int>(), std::stoi(rows[i].at("condition")));
    EXPECT_FLOAT_EQ(j["credit"].get<float>(), std::stof(rows[i].at("credit")));
    ++i;
  }
  EXPECT_EQ(i, rows.size());
  // And the HDF5 beside the source layout holds each source demo's columns at full length.
  H5::H5File by_origin(path("labels_by_origin.h5"), H5F_ACC_RDONLY);
  H5::Group demo = by_origin.openGroup("bowl_on_plate_rollouts_round1.hdf5/demo_3");
  EXPECT_EQ(hdf5::read_string_attr(demo, "pace_demo").value_or(""), "demo_9");
  EXPECT_EQ(static_cast<int64_t>(hdf5::read_float_vector(demo, "credit").size()),
            source_actions.at("bowl_on_plate_rollouts_round1.hdf5:demo_3").first);
}

TEST_F(OwnDataDoc, ARolloutFileWithoutOutcomesIsRefusedAsThePageSays) {
  // The page quotes the refusal; the command is the page's rollout import without --outcomes.
  const std::string quoted = "pace: error: bowl_on_plate_rollouts_round1.hdf5:demo_0: rollout without an outcome";
  const auto at = page_.find(quoted);
  ASSERT_NE(at, std::string::npos);
  const std::string expected = page_.substr(at, page_.find('\n', at) - at) + "\n";
  auto refused = run_command(pace_in_dir(
      "data import bowl_on_plate_rollouts_round1.hdf5 --format libero --step-limit 90 --source rollout --round 1 "
      "--out refused.h5"));
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_EQ(refused.output, expected);
  EXPECT_FALSE(fs::exists(path("refused.h5")));
}

TEST_F(OwnDataDoc, ASourceWhoseFrameCountChangedIsRefused) {
  // A "re-release" of the demo file: demo_2 lost two frames (as a no-op filter would cut them).
  const fs::path changed = root_ / "rereleased";
  fs::create_directories(changed);
  for (const char* file : {"bowl_on_plate_demo.hdf5", "bowl_on_plate_rollouts_round1.hdf5"}) {
    fs::copy_file(path(file), changed / file, fs::copy_options::overwrite_existing);
  }
  int64_t before = 0;
  {
    H5::H5File h5((changed / "bowl_on_plate_demo.hdf5").string(), H5F_ACC_RDWR);
    H5::Group demo = h5.openGroup("data/demo_2");
    auto actions = read_double_matrix(demo, "actions", &before);
    actions.resize(static_cast<size_t>((before - 2) * 7));
    demo.unlink("actions");
    hsize_t dims[2] = {static_cast<hsize_t>(before - 2), 7};
    H5::DataSet ds = demo.createDataSet("actions", H5::PredType::NATIVE_DOUBLE, H5::DataSpace(2, dims));
    ds.write(actions.data(), H5::PredType::NATIVE_DOUBLE);
    demo.removeAttr("num_samples");
    hdf5::write_int_attr(demo, "num_samples", before - 2);
  }
  auto refused = run_command(pace_in_dir("credit export --data annotated.h5 --labels labels.h5 --out never.csv "
                                         "--source-dir " + changed.string()));
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_EQ(refused.output, "pace: error: " + (changed / "bowl_on_plate_demo.hdf5").string() + ":demo_2: has " +
                                std::to_string(before - 2) + " frames but the store's demo_2 (imported from it) has " +
                                std::to_string(before) +
                                ": the source changed since the import (re-released LIBERO sets drop no-op frames "
                                "and failed demos), so its frame indices would not match the labels\n");
  EXPECT_FALSE(fs::exists(path("never.csv")));
}

}  // namespace
}  // namespace pace

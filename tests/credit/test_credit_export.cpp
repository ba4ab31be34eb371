// `pace credit export`'s table: every row's source, frame and labels against a store and a
// labels file built here by hand; the frame-count check against the source files.
#include "credit/credit_export.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/csv.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "data/hdf5_io.h"
#include "data/labels_store.h"
#include "support/error_of.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;
const fs::path dir = testing_support::scratch_dir("credit_export");

using testing_support::error_of;

// A source file in the robomimic/LIBERO layout with demos of the given lengths (actions only).
void write_source(const std::string& path, const std::map<std::string, int64_t>& demos) {
  H5::H5File file(path, H5F_ACC_TRUNC);
  H5::Group data = file.createGroup("data");
  for (const auto& [name, T] : demos) {
    H5::Group demo = data.createGroup(name);
    hdf5::write_int_attr(demo, "num_samples", T);
    hdf5::write_float_array(demo, "actions", NdArray<float>({T, 7}));
  }
}

struct Fixture {
  std::string store = (dir / "store.h5").string();
  std::string labels = (dir / "labels.h5").string();
  LabelsFile written;
  Fixture() {
    EpisodeWriter w = EpisodeWriter::create(store);
    // demo_0 from a.hdf5:demo_5 (4 frames), demo_1 from b.hdf5:demo_0 (3 frames, a failed rollout).
    Episode a = testing_support::make_episode(4, 1, true);
    a.info.origin_file = "a.hdf5";
    a.info.origin_demo = "demo_5";
    Episode b = testing_support::make_episode(3, 2, false);
    b.info.origin_file = "b.hdf5";
    b.info.origin_demo = "demo_0";
    b.info.round = 1;
    w.add(a);
    w.add(b);
    w.commit();
    write_source((dir / "a.hdf5").string(), {{"demo_5", 4}, {"demo_6", 9}});
    write_source((dir / "b.hdf5").string(), {{"demo_0", 3}});
    written.number_attrs["gamma"] = 1.0;
    written.episodes["demo_0"].floats["credit"] = {0.5f, -1.25f, 0.0f, 2.0f};
    written.episodes["demo_0"].floats["cost_hat"] = {4.0f, 3.0f, std::nanf(""), 1.0f};
    written.episodes["demo_0"].ints["condition"] = {1, 1, 1, 1};
    written.episodes["demo_0"].ints["phase_pred"] = {0, 0, 1, 2};
    written.episodes["demo_1"].floats["credit"] = {-3.0f, 0.125f, 1e-7f};
    written.episodes["demo_1"].floats["cost_hat"] = {9.0f, 8.0f, 7.0f};
    written.episodes["demo_1"].ints["condition"] = {2, 0, 1};
    written.episodes["demo_1"].ints["phase_pred"] = {0, 1, 1};
    write_labels(labels, written);
  }
};

std::vector<std::vector<std::string>> csv_rows(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  std::vector<std::vector<std::string>> rows;
  while (std::getline(in, line)) rows.push_back(split_csv_line(line));
  return rows;
}

TEST(CreditExport, OneRowPerFrameKeyedBySourceFileDemoAndFrame) {
  Fixture f;
  const std::string csv = (dir / "t.csv").string(), jsonl = (dir / "t.jsonl").string(), h5 = (dir / "t.h5").string();
  CreditExportResult result = export_credit(f.store, f.labels, {csv, jsonl, h5}, CreditExportOptions{});
  EXPECT_EQ(result.rows, 7);
  EXPECT_EQ(result.episodes, 2);
  EXPECT_EQ(result.sources_checked, 2);
  const auto rows = csv_rows(csv);
  ASSERT_EQ(rows.size(), 8u);
  EXPECT_EQ(rows[0], (std::vector<std::string>{"source_file", "source_demo", "frame", "episode", "episode_index",
                                               "index", "task_id", "success", "source", "round", "condition", "credit",
                                               "cost_hat", "phase_pred"}));
  EXPECT_EQ(rows[3], (std::vector<std::string>{"a.hdf5", "demo_5", "2", "demo_0", "0", "2", "0", "1", "demo", "1", "1",
                                               "0", "nan", "1"}));
  EXPECT_EQ(rows[5], (std::vector<std::string>{"b.hdf5", "demo_0", "0", "demo_1", "1", "4", "0", "0", "rollout", "1",
                                               "2", "-3", "9", "0"}));
  EXPECT_EQ(rows[7][11], "1.00000001e-07");  // float32 written to round-trip
  EXPECT_EQ(std::stof(rows[7][11]), 1e-7f);

  std::ifstream in(jsonl);
  std::vector<nlohmann::json> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(lines.size(), 7u);
  EXPECT_EQ(lines[2]["source_file"], "a.hdf5");
  EXPECT_EQ(lines[2]["frame"], 2);
  EXPECT_TRUE(lines[2]["cost_hat"].is_null());
  EXPECT_EQ(lines[2]["phase_pred"], 1);
  EXPECT_EQ(lines[4]["success"], false);
  EXPECT_EQ(lines[4]["source"], "rollout");
  EXPECT_EQ(lines[4]["credit"].get<float>(), -3.0f);
  EXPECT_EQ(lines[5]["condition"], 0);

  H5::H5File by_origin(h5, H5F_ACC_RDONLY);
  H5::Group g = by_origin.openGroup("b.hdf5/demo_0");
  EXPECT_EQ(hdf5::read_string_attr(g, "pace_demo").value_or(""), "demo_1");
  EXPECT_EQ(hdf5::read_float_vector(g, "credit"), f.written.episodes.at("demo_1").floats.at("credit"));
  EXPECT_EQ(hdf5::read_i16_vector(g, "condition"), f.written.episodes.at("demo_1").ints.at("condition"));
  EXPECT_EQ(hdf5::read_double_attr(by_origin, "gamma").value_or(0.0), 1.0);
}

TEST(CreditExport, ASourceOfAnotherLengthOrMissingIsRefusedAndNothingIsWritten) {
  Fixture f;
  const std::string csv = (dir / "never.csv").string();
  write_source((dir / "b.hdf5").string(), {{"demo_0", 2}});  // re-released: a frame dropped
  EXPECT_EQ(error_of([&] { export_credit(f.store, f.labels, {csv}, CreditExportOptions{}); }),
            (dir / "b.hdf5").string() +
                ":demo_0: has 2 frames but the store's demo_1 (imported from it) has 3: the source changed since the "
                "import (re-released LIBERO sets drop no-op frames and failed demos), so its frame indices would not "
                "match the labels");
  write_source((dir / "b.hdf5").string(), {{"demo_1", 3}});
  EXPECT_EQ(error_of([&] { export_credit(f.store, f.labels, {csv}, CreditExportOptions{}); }),
            (dir / "b.hdf5").string() +
                ":demo_0: no such demo, yet the store's demo_1 was imported from it: not the file that was imported");
  CreditExportOptions elsewhere;
  elsewhere.source_dir = (dir / "nowhere").string();
  EXPECT_EQ(error_of([&] { export_credit(f.store, f.labels, {csv}, elsewhere); }),
            (dir / "nowhere" / "a.hdf5").string() +
                ": source file not found (the store's demo_0 was imported from it): give --source-dir FOLDER where it "
                "is, or --no-source-check");
  EXPECT_FALSE(fs::exists(csv));
  elsewhere.check_sources = false;
  EXPECT_EQ(export_credit(f.store, f.labels, {csv}, elsewhere).rows, 7);
  EXPECT_EQ(error_of([&] { export_credit(f.store, f.labels, {(dir / "t.parquet").string()}, elsewhere); }),
            (dir / "t.parquet").string() + ":--out: unknown table format (by extension: .csv, .jsonl, .h5)");
  EXPECT_EQ(error_of([&] { export_credit(f.store, f.labels, {f.labels}, elsewhere); }),
            f.labels + ":--out: would overwrite an input");
}

TEST(CreditExport, LabelsOfAnotherStoreAreRefused) {
  Fixture f;
  LabelsFile short_labels = f.written;
  short_labels.episodes["demo_1"].floats["credit"].pop_back();
  short_labels.episodes["demo_1"].floats["cost_hat"].pop_back();
  short_labels.episodes["demo_1"].ints["condition"].pop_back();
  short_labels.episodes["demo_1"].ints["phase_pred"].pop_back();
  const std::string other = (dir / "other_labels.h5").string();
  write_labels(other, short_labels);
  EXPECT_EQ(error_of([&] { export_credit(f.store, other, {(dir / "x.csv").string()}, CreditExportOptions{}); }),
            other + ":demo_1:cost_hat: has 2 frames but the demo in " + f.store + " has 3");
}

}  // namespace
}  // namespace pace

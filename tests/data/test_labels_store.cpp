#include "data/labels_store.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "data/episode_store.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

const auto dir = testing_support::scratch_dir("labels");

TEST(LabelsStore, RoundTripsColumnsAndAttributes) {
  LabelsFile labels;
  labels.number_attrs["gamma"] = 0.99;
  labels.string_attrs["thresholds"] = R"({"0":{"tau_pos":1.5}})";
  labels.episodes["demo_0"].floats["credit"] = {0.5f, -1.0f, 2.0f};
  labels.episodes["demo_0"].ints["condition"] = {1, 2, 0};
  const std::string path = (dir / "labels.h5").string();
  write_labels(path, labels);
  LabelsFile back = read_labels(path);
  EXPECT_DOUBLE_EQ(back.number_attrs.at("gamma"), 0.99);
  EXPECT_EQ(back.string_attrs.at("thresholds"), labels.string_attrs["thresholds"]);
  EXPECT_EQ(back.episodes.at("demo_0").floats.at("credit"), labels.episodes["demo_0"].floats["credit"]);
  EXPECT_EQ(back.episodes.at("demo_0").ints.at("condition"), labels.episodes["demo_0"].ints["condition"]);
}

TEST(LabelsStore, RaggedColumnsAreRejectedAndNothingIsWritten) {
  LabelsFile labels;
  labels.episodes["demo_0"].floats["a"] = {1, 2, 3};
  labels.episodes["demo_0"].floats["b"] = {1, 2};
  const std::string path = (dir / "ragged.h5").string();
  EXPECT_THROW(write_labels(path, labels), Error);
  EXPECT_FALSE(std::filesystem::exists(path));
}

TEST(LabelsStore, MismatchWithTheDataIsNamed) {
  const std::string data_path = (dir / "data.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(data_path);
    writer.add(testing_support::make_episode(4, 1, true));
    writer.add(testing_support::make_episode(5, 2, true));
    writer.commit();
  }
  EpisodeReader reader(data_path);
  LabelsFile labels;
  labels.episodes["demo_0"].floats["credit"] = {0, 0, 0, 0};
  labels.episodes["demo_1"].floats["credit"] = {0, 0, 0};
  try {
    check_labels_match(labels, "l.h5", reader);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "l.h5:demo_1:credit: has 3 frames but the demo in " + data_path + " has 5");
  }
  labels.episodes.erase("demo_1");
  try {
    check_labels_match(labels, "l.h5", reader);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), "l.h5:demo_1: no labels for demo of " + data_path);
  }
  labels.episodes["demo_1"].floats["credit"] = {0, 0, 0, 0, 0};
  labels.episodes["demo_5"].floats["credit"] = {0};
  EXPECT_THROW(check_labels_match(labels, "l.h5", reader), Error);
  labels.episodes.erase("demo_5");
  EXPECT_NO_THROW(check_labels_match(labels, "l.h5", reader));
}

}  // namespace
}  // namespace pace

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "data/dataset_summary.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

TEST(DatasetSummary, CountsTasksSourcesAndCoverage) {
  const std::string path = (testing_support::scratch_dir("summary") / "s.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(testing_support::make_episode(10, 1, true, 0, 0));
    writer.add(testing_support::make_episode(10, 2, false, 0, 0));
    writer.add(testing_support::make_episode(6, 3, true, 4, 1));
    writer.set_mask("valid", {"demo_2"});
    writer.commit();
  }
  DatasetSummary s = summarize_store(path);
  EXPECT_EQ(s.episodes, 3);
  EXPECT_EQ(s.frames, 26);
  ASSERT_EQ(s.tasks.size(), 2u);
  EXPECT_DOUBLE_EQ(s.tasks[0].success_rate(), 0.5);
  EXPECT_DOUBLE_EQ(s.tasks[1].success_rate(), 1.0);
  EXPECT_EQ(s.sources.at("demo"), 2);
  EXPECT_EQ(s.sources.at("rollout"), 1);
  EXPECT_EQ(s.frames_with_phase, 26);
  EXPECT_EQ(s.frames_with_progress, 26 - 3);  // the last frame of each is NaN
  EXPECT_EQ(s.mask_sizes.at("valid"), 1);
  auto j = nlohmann::json::parse(s.to_json());
  EXPECT_EQ(j["episodes"], 3);
  EXPECT_EQ(j["tasks"][1]["task_id"], 1);
  EXPECT_NE(s.to_text().find("SR  50.0%"), std::string::npos) << s.to_text();
  // Issue 16: the text names each task's instruction, not only its name.
  EXPECT_NE(s.to_text().find("\"put the red block in the basket\""), std::string::npos) << s.to_text();
  EXPECT_EQ(j["tasks"][0]["instruction"], "put the red block in the basket");
}

TEST(DatasetSummary, ListsEveryEpisodeWithItsOriginFramesAndOutcome) {
  const std::string path = (testing_support::scratch_dir("summary") / "episodes.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    Episode demo = testing_support::make_episode(10, 1, true, 0, 0);
    demo.info.origin_file = "KITCHEN_demo.hdf5";
    demo.info.origin_demo = "demo_7";
    writer.add(demo);
    Episode rollout = testing_support::make_episode(12, 2, false, 0, 0);
    rollout.info.source = EpisodeSource::kRollout;
    rollout.info.round = 2;
    writer.add(rollout);
    writer.commit();
  }
  DatasetSummary s = summarize_store(path);
  ASSERT_EQ(s.episode_list.size(), 2u);
  EXPECT_EQ(s.to_text().find("episodes:\n"), std::string::npos);  // only when asked
  const std::string text = s.to_text(true);
  EXPECT_NE(text.find("    name       origin                   task  frames outcome  source     round  phased\n"
                      "    demo_0     KITCHEN_demo.hdf5:demo_7    0      10 success  demo           1      10\n"
                      "    demo_1     -                           0      12 failure  rollout        2      12\n"),
            std::string::npos)
      << text;
  auto j = nlohmann::json::parse(s.to_json(true));
  EXPECT_EQ(j["episodes_list"][0]["origin"], "KITCHEN_demo.hdf5:demo_7");
  EXPECT_EQ(j["episodes_list"][0]["origin_demo"], "demo_7");
  EXPECT_EQ(j["episodes_list"][1]["origin"], "");
  EXPECT_EQ(j["episodes_list"][1]["frames"], 12);
  EXPECT_EQ(j["episodes_list"][1]["success"], false);
  EXPECT_EQ(j["episodes_list"][1]["source"], "rollout");
  EXPECT_EQ(j["episodes_list"][1]["round"], 2);
  EXPECT_FALSE(nlohmann::json::parse(s.to_json()).contains("episodes_list"));
}

}  // namespace
}  // namespace pace

#include "targets/target_labels.h"

#include <gtest/gtest.h>

#include "core/error.h"
#include "data/episode_store.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

TEST(TargetLabels, StoreTargetsMatchEquationTwo) {
  const std::string path = (testing_support::scratch_dir("target_labels") / "d.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path);
    writer.add(testing_support::make_episode(10, 1, true));   // step_limit 300
    writer.add(testing_support::make_episode(12, 2, false));
    writer.commit();
  }
  LabelsFile labels = target_labels_for_store(path, CostConfig{});
  const auto& success = labels.episodes.at("demo_0").floats.at("cost_target");
  const auto& failure = labels.episodes.at("demo_1").floats.at("cost_target");
  EXPECT_FLOAT_EQ(success.front(), 10.0f);
  EXPECT_FLOAT_EQ(success.back(), 1.0f);
  EXPECT_FLOAT_EQ(failure.front(), 12.0f + 300.0f);  // C_fail = step limit
  EXPECT_FLOAT_EQ(failure.back(), 1.0f + 300.0f);
  // Normalised by a failure at the step limit: 300 + 300.
  const auto& failure_norm = labels.episodes.at("demo_1").floats.at("cost_target_norm");
  EXPECT_NEAR(failure_norm.front(), 312.0 / 600.0, 1e-6);
  RemainingCostModel model = RemainingCostModel::from_json(labels.string_attrs.at("cost_model"));
  EXPECT_DOUBLE_EQ(model.c_fail(0), 300.0);
  EXPECT_DOUBLE_EQ(model.normalizer().max_cost(0), 600.0);
}

TEST(TargetLabels, ExplicitCFailAndGammaOverride) {
  EpisodeInfo info;
  info.name = "demo_0";
  info.num_samples = 3;
  info.task_id = 2;
  info.success = false;
  info.step_limit = 0;
  CostConfig config;
  config.gamma = 0.5;
  config.c_fail = 8.0;
  RemainingCostModel model = RemainingCostModel::fit({info}, config);
  auto y = model.targets(info);
  // y_2 = 1 + 0.5*8 = 5, y_1 = 1 + 0.5*5 = 3.5, y_0 = 1 + 0.5*3.5 = 2.75
  EXPECT_EQ(y, (std::vector<double>{2.75, 3.5, 5.0}));
  RemainingCostModel back = RemainingCostModel::from_json(model.to_json());
  EXPECT_EQ(back.targets(info), y);
  EXPECT_EQ(back.targets_norm(info), model.targets_norm(info));
}

TEST(TargetLabels, UnknownTaskWithoutCFailIsAnError) {
  EpisodeInfo info;
  info.name = "demo_0";
  info.num_samples = 3;
  EXPECT_THROW(RemainingCostModel::fit({info}, CostConfig{}), Error);
}

}  // namespace
}  // namespace pace

// Credit from the simulator's privileged progress (the diagnostic upper bound of
// credit/phase_progress_credit.h): the cost is the potential's complement, the credit is eq (10)
// of that cost, the conditions follow from it, and the critic's own columns are kept.
#include "credit/phase_progress_credit.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "core/config.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

// T frames of task 0 (2 phases, step limit 40) whose potential rises by `rate` per frame and
// then stays (a stall) once it reaches `reach`; phase 1 from potential 0.5 on.
Episode progress_episode(int64_t T, double rate, double reach, bool success, EpisodeSource source) {
  Episode e;
  e.info.num_samples = T;
  e.info.task_id = 0;
  e.info.instruction = "put the bowl on the plate";
  e.info.success = success;
  e.info.source = source;
  e.info.step_limit = 40;
  e.info.num_phases = 2;
  e.actions = NdArray<float>({T, kActionDim}, 0.0f);
  e.float_obs["proprio"] = NdArray<float>({T, 2}, 0.0f);
  for (int64_t t = 0; t < T; ++t) {
    const double o = std::min(reach, rate * static_cast<double>(t + 1));
    const int phase = o >= 0.5 && o < 1.0 ? 1 : (o >= 1.0 ? 1 : 0);
    e.phase.push_back(static_cast<int16_t>(phase));
    // q within the phase: o = (phase + q) / 2.
    e.progress_external.push_back(static_cast<float>(2.0 * o - phase));
    e.progress.push_back(static_cast<float>(2.0 * o - phase));
  }
  return e;
}

TEST(PrivilegedProgressCost, IsTheTypicalLengthTimesOneMinusThePotential) {
  Episode e;
  e.info.name = "demo_0";
  e.info.num_phases = 2;
  e.phase = {0, 0, 1, 1};
  e.progress_external = {0.5f, 1.0f, 0.5f, 1.0f};
  // o = 0.25, 0.5, 0.75, 1.0 -> 100 * (1 - o).
  const std::vector<double> cost = privileged_progress_cost(e, 100.0);
  ASSERT_EQ(cost.size(), 4u);
  EXPECT_DOUBLE_EQ(cost[0], 75.0);
  EXPECT_DOUBLE_EQ(cost[1], 50.0);
  EXPECT_DOUBLE_EQ(cost[2], 25.0);
  EXPECT_DOUBLE_EQ(cost[3], 0.0);
}

TEST(PrivilegedProgressCost, RefusesAnEpisodeWithoutPrivilegedProgressOrWithABadPhase) {
  Episode e;
  e.info.name = "demo_7";
  e.info.num_phases = 2;
  e.phase = {0, 1};
  try {
    privileged_progress_cost(e, 10.0);
    FAIL() << "no progress_external accepted";
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("demo_7"), std::string::npos) << err.what();
    EXPECT_NE(std::string(err.what()).find("progress_external"), std::string::npos) << err.what();
  }
  e.progress_external = {0.0f, 0.5f};
  e.phase = {0, 2};  // phase 2 of a 2-phase task
  EXPECT_THROW(privileged_progress_cost(e, 10.0), Error);
}

TEST(PrivilegedProgressCredit, ReplacesCreditAndConditionsAndKeepsTheCriticsColumns) {
  const auto dir = testing_support::scratch_dir("privileged_credit");
  const std::string path = (dir / "data.h5").string();
  std::vector<Episode> episodes;
  episodes.push_back(progress_episode(20, 0.05, 1.0, true, EpisodeSource::kDemo));      // L = 20
  episodes.push_back(progress_episode(20, 0.05, 1.0, true, EpisodeSource::kRollout));   // as fast as the demo
  episodes.push_back(progress_episode(40, 0.05, 0.3, false, EpisodeSource::kRollout));  // stalls at 0.3
  std::vector<std::string> names;
  {
    EpisodeWriter w = EpisodeWriter::create(path);
    for (const Episode& e : episodes) names.push_back(w.add(e));
    w.commit();
  }
  std::vector<EpisodeInfo> infos = EpisodeReader(path).episodes();
  CostConfig cost_config;
  const RemainingCostModel costs = RemainingCostModel::fit(infos, cost_config);

  // A labelling as label_episodes leaves it, with a recognisable critic column.
  CreditLabelling labelling;
  for (const EpisodeInfo& info : infos) {
    labelling.labels.episodes[info.name].floats["cost_hat"] = std::vector<float>(info.num_samples, 7.0f);
    labelling.labels.episodes[info.name].floats["credit"] = std::vector<float>(info.num_samples, 0.0f);
  }
  CreditConfig config;
  config.horizon = 4;
  use_privileged_progress_credit(labelling, path, config, costs);

  EXPECT_EQ(labelling.labels.string_attrs.at("credit_source"), "privileged_progress");
  const double typical = 20.0;  // the mean length of task 0's successes (both 20)
  for (size_t i = 0; i < infos.size(); ++i) {
    const EpisodeLabels& l = labelling.labels.episodes.at(infos[i].name);
    EXPECT_EQ(l.floats.at("cost_hat"), std::vector<float>(infos[i].num_samples, 7.0f)) << "critic column changed";
    const std::vector<double> cost = privileged_progress_cost(episodes[i], typical);
    const std::vector<double> want =
        credit_scores(cost, infos[i].success, costs.c_fail(0), costs.gamma(), config.horizon);
    ASSERT_EQ(l.floats.at("credit").size(), want.size());
    for (size_t t = 0; t < want.size(); ++t) {
      EXPECT_NEAR(l.floats.at("credit")[t], want[t], 1e-4) << infos[i].name << " t " << t;
      EXPECT_NEAR(l.floats.at("cost_privileged")[t], cost[t], 1e-4) << infos[i].name << " t " << t;
    }
    EXPECT_EQ(l.ints.at("condition"), labelling.conditions.condition.at(infos[i].name));
  }
  // A success that advances at the demonstration's rate has zero credit until its end
  // (20 x 0.05 per frame = one step of cost per step); every frame of the failure's stall
  // (potential 0.3 from frame 5 on, windows not reaching its end) has credit -H and is
  // negative: the task's 30% quantile lies in the stall.
  const EpisodeLabels& fast = labelling.labels.episodes.at(infos[1].name);
  EXPECT_NEAR(fast.floats.at("credit")[0], 0.0, 1e-4);
  const EpisodeLabels& stall = labelling.labels.episodes.at(infos[2].name);
  for (size_t t = 5; t + 4 < 40; ++t) {
    EXPECT_NEAR(stall.floats.at("credit")[t], -4.0, 1e-4) << "t " << t;
    EXPECT_EQ(stall.ints.at("condition")[t], static_cast<int16_t>(Condition::kNegative)) << "t " << t;
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace pace

namespace pace {
namespace {

TEST(CreditConfigSource, ReadsCostOrPhaseProgressAndRefusesAnythingElse) {
  {
    ConfigDocument doc = ConfigDocument::from_string("[credit]\nsource = \"phase_progress\"\n", "a.toml");
    ConfigSection section = doc.section("credit");
    CreditConfig config;
    EXPECT_EQ(config.source, CreditSource::kCost);  // the paper's eq (10) unless a config says otherwise
    config.overlay(section);
    EXPECT_EQ(config.source, CreditSource::kPhaseProgress);
  }
  ConfigDocument doc = ConfigDocument::from_string("[credit]\nsource = \"oracle\"\n", "b.toml");
  ConfigSection section = doc.section("credit");
  CreditConfig config;
  try {
    config.overlay(section);
    FAIL() << "an unknown source was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("phase_progress"), std::string::npos) << e.what();  // lists the valid ones
    EXPECT_NE(std::string(e.what()).find("b.toml"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("credit.source"), std::string::npos) << e.what();
  }
}

TEST(TypicalSuccessLengths, MeanOfSuccessesElseTheStepLimitElseTheLongestEpisode) {
  auto info = [](int64_t task, int64_t length, bool success, int64_t limit) {
    EpisodeInfo i;
    i.task_id = task;
    i.num_samples = length;
    i.success = success;
    i.step_limit = limit;
    return i;
  };
  const auto typical = typical_success_lengths(
      {info(0, 30, true, 100), info(0, 50, true, 100), info(0, 100, false, 100), info(1, 100, false, 100),
       info(2, 70, false, 0), info(2, 90, false, 0)});
  EXPECT_DOUBLE_EQ(typical.at(0), 40.0);
  EXPECT_DOUBLE_EQ(typical.at(1), 100.0);
  EXPECT_DOUBLE_EQ(typical.at(2), 90.0);
}

}  // namespace
}  // namespace pace

// Recording: collected episodes carry phases, progress and metadata, pass validate_store,
// and do not depend on the thread count.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <regex>
#include <string>

#include <unistd.h>

#include "core/error.h"
#include "core/progress.h"
#include "data/episode_store.h"
#include "data/validation.h"
#include "sim/collect.h"
#include "sim/png.h"
#include "sim/tasks/tasks.h"

namespace pace::sim {
namespace {

std::filesystem::path scratch(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("pace_sim_" + name + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir;
}

ActionSourceFactory expert_factory(double noise) {
  ExpertSettings settings;
  settings.noise = noise;
  return [settings](const std::vector<const Env*>& envs) { return std::make_unique<ExpertActionSource>(envs, settings); };
}

std::vector<Episode> collect(const CollectOptions& options, double noise) {
  std::vector<Episode> out;
  collect_episodes(options, expert_factory(noise), [&](const Episode& e) { out.push_back(e); });
  return out;
}

TEST(SimCollect, RecordedEpisodesValidateAndCarryLabels) {
  CollectOptions options;
  options.task_ids = {0, 3};
  options.episodes_per_task = 2;
  options.seed = 5;
  options.num_threads = 2;
  auto path = (scratch("collect") / "demos.h5").string();
  {
    EpisodeWriter writer = EpisodeWriter::create(path, sim_env_args(options.env));
    auto summary = collect_episodes(options, expert_factory(0.0), [&](const Episode& e) { writer.add(e); });
    writer.commit();
    EXPECT_EQ(summary.episodes, 4);
    EXPECT_EQ(summary.successes, 4);
  }
  auto report = validate_store(path);
  for (const auto& p : report.problems) ADD_FAILURE() << p;
  EXPECT_EQ(report.episodes_checked, 4);
  Dataset data = load_dataset(path);
  ASSERT_EQ(data.episodes.size(), 4u);
  const Episode& e = data.episodes[2];
  EXPECT_EQ(e.info.task_id, 3);
  EXPECT_EQ(e.info.task_name, "stove_pot");
  EXPECT_EQ(e.info.source, EpisodeSource::kDemo);
  EXPECT_EQ(e.info.init_state, 0);
  EXPECT_EQ(e.info.num_phases, 3);
  EXPECT_EQ(e.info.step_limit, make_task(3)->step_limit());
  EXPECT_EQ(e.info.seed, static_cast<int64_t>(episode_seed(5, 3, 0)));
  EXPECT_TRUE(e.info.success);
  EXPECT_EQ(e.phase.front(), 0);
  EXPECT_EQ(e.phase.back(), 2);
  EXPECT_FLOAT_EQ(e.progress.back(), 1.0f);
  EXPECT_EQ(e.progress_external.size(), e.phase.size());
  EXPECT_EQ(e.float_obs.at(kObsState).shape[1], kStateSize);
}

TEST(SimCollect, FailedEpisodeKeepsAnEstimateForItsFinalPhase) {
  CollectOptions options;
  options.task_ids = {7};
  options.episodes_per_task = 1;
  options.num_threads = 1;
  // A noise so strong that the expert cannot finish in time.
  ExpertSettings settings;
  settings.noise = 10.0;
  std::vector<Episode> out;
  collect_episodes(options, [settings](const std::vector<const Env*>& envs) {
    return std::make_unique<ExpertActionSource>(envs, settings);
  }, [&](const Episode& e) { out.push_back(e); });
  ASSERT_EQ(out.size(), 1u);
  const Episode& e = out[0];
  ASSERT_FALSE(e.info.success);
  EXPECT_EQ(e.length(), e.info.step_limit);
  EXPECT_FALSE(std::isnan(e.progress.back()));  // from progress_external
  EXPECT_NO_THROW(check_episode(e));
}

TEST(SimCollect, IndependentOfThreadCount) {
  CollectOptions options;
  options.task_ids = {1};
  options.episodes_per_task = 3;
  options.seed = 11;
  options.num_threads = 1;
  options.num_envs = 1;
  auto one = collect(options, 0.5);
  options.num_threads = 2;
  options.num_envs = 2;
  auto two = collect(options, 0.5);
  ASSERT_EQ(one.size(), two.size());
  for (size_t i = 0; i < one.size(); ++i) {
    EXPECT_EQ(one[i].actions.values, two[i].actions.values) << i;
    EXPECT_EQ(one[i].float_obs.at(kObsState).values, two[i].float_obs.at(kObsState).values) << i;
    EXPECT_EQ(one[i].phase, two[i].phase) << i;
  }
}

// Episodes finish out of order across the environments but are written in order; the bar's
// "success k/n" counts written episodes, so k never exceeds n (it once read "success 11/10").
TEST(SimCollect, ProgressCountsSuccessesOfWrittenEpisodesOnly) {
  CollectOptions o;
  o.task_ids = {0, 3};
  o.episodes_per_task = 8;
  o.num_envs = 8;  // all episodes of a task at once: lengths differ, so they finish out of order
  o.num_threads = 2;
  o.env.state = true;
  ExpertSettings expert;
  expert.noise = 0.3;
  ::testing::internal::CaptureStderr();
  {
    ProgressBar bar("collect", 16, true);
    collect_episodes(o, expert_factory(expert), [](const Episode&) {}, &bar);
    bar.finish();
  }
  const std::string err = ::testing::internal::GetCapturedStderr();
  const std::regex pattern("success ([0-9]+)/([0-9]+)");
  int lines = 0;
  for (auto it = std::sregex_iterator(err.begin(), err.end(), pattern); it != std::sregex_iterator(); ++it) {
    ++lines;
    EXPECT_LE(std::stoi((*it)[1]), std::stoi((*it)[2])) << it->str();
  }
  EXPECT_GE(lines, 2) << err;  // the bar draws at most every few percent off a terminal
}

TEST(SimCollect, BadOptionsAreErrors) {
  CollectOptions options;
  options.task_ids = {0};
  options.episodes_per_task = 0;
  EXPECT_THROW(collect(options, 0.0), Error);
  options.episodes_per_task = 1;
  options.task_ids = {42};
  EXPECT_THROW(collect(options, 0.0), Error);
}

TEST(SimPng, EncodesASignatureAndChunks) {
  std::vector<uint8_t> rgb(4 * 3 * 3, 200);
  auto bytes = encode_png(4, 3, rgb);
  ASSERT_GT(bytes.size(), 8u + 25u + 12u);
  EXPECT_EQ(bytes[1], 'P');
  EXPECT_EQ(std::string(bytes.begin() + 12, bytes.begin() + 16), "IHDR");
  EXPECT_THROW(encode_png(5, 3, rgb), Error);
}

}  // namespace
}  // namespace pace::sim

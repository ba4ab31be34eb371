// Replayed camera observations (sim/replay.h): the pictures rendered on a replay of a
// recording's actions are bitwise the ones the recording stored, on noisy episodes of two
// tasks; a recording the replay does not reproduce, or one without its initial state, is a
// clear error naming the episode.
#include <gtest/gtest.h>

#include <string>

#include "core/error.h"
#include "sim/collect.h"
#include "sim/replay.h"

using namespace pace;
using namespace pace::sim;

namespace {

// One noisy-expert episode of `task` recorded with both cameras at 24 x 24 pixels.
Episode recorded_with_cameras(int64_t task, int64_t init_state) {
  CollectOptions options;
  options.task_ids = {task};
  options.episodes_per_task = 1;
  options.first_init_state = init_state;
  options.num_threads = 1;
  options.seed = 99;
  options.env.agentview_rgb = true;
  options.env.eye_in_hand_rgb = true;
  options.env.image_size = 24;
  ExpertSettings expert;
  expert.noise = 0.5;  // actions far from the expert's own: the replay must follow the recording
  Episode out;
  collect_episodes(options, expert_factory(expert), [&](const Episode& e) { out = e; });
  out.info.name = "demo_" + std::to_string(task);
  return out;
}

EnvOptions both_cameras(int size) {
  EnvOptions cameras;
  cameras.agentview_rgb = true;
  cameras.eye_in_hand_rgb = true;
  cameras.image_size = size;
  return cameras;
}

}  // namespace

TEST(ReplayCameraObservations, GivesThePicturesTheRecordingStored) {
  for (int64_t task : {0, 2}) {
    const Episode recorded = recorded_with_cameras(task, 7);
    ASSERT_GT(recorded.length(), 10);
    Episode without = recorded;
    without.image_obs.clear();  // what a state-only recording keeps
    const auto replayed = replay_camera_observations(without, both_cameras(24));
    ASSERT_EQ(replayed.size(), 2u);
    for (const char* key : {kObsAgentviewRgb, kObsEyeInHandRgb}) {
      const auto& want = recorded.image_obs.at(key);
      const auto& got = replayed.at(key);
      EXPECT_EQ(got.shape, want.shape) << key;
      EXPECT_TRUE(got.values == want.values) << "task " << task << " " << key;
    }
  }
}

TEST(ReplayCameraObservations, RendersOnlyTheCamerasAskedForAtTheirSize) {
  const Episode recorded = recorded_with_cameras(0, 11);
  EnvOptions agentview;
  agentview.agentview_rgb = true;
  agentview.image_size = 16;
  const auto replayed = replay_camera_observations(recorded, agentview);
  ASSERT_EQ(replayed.size(), 1u);
  EXPECT_EQ(replayed.at(kObsAgentviewRgb).shape, (std::vector<int64_t>{recorded.length(), 16, 16, 3}));
}

TEST(ReplayCameraObservations, ARecordingTheReplayDoesNotReproduceIsAnError) {
  Episode tampered = recorded_with_cameras(0, 13);
  tampered.float_obs.at(kObsState).at(4, 0) += 0.01f;
  try {
    replay_camera_observations(tampered, both_cameras(16));
    ADD_FAILURE() << "a tampered recording was replayed";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("frame 4"), std::string::npos) << what;
    EXPECT_NE(what.find("demo_0"), std::string::npos) << what;
  }
  Episode unknown = recorded_with_cameras(0, 13);
  unknown.info.init_state = -1;
  EXPECT_THROW(replay_camera_observations(unknown, both_cameras(16)), Error);
  Episode other_limit = recorded_with_cameras(0, 13);
  other_limit.info.step_limit += 1;
  EXPECT_THROW(replay_camera_observations(other_limit, both_cameras(16)), Error);
}

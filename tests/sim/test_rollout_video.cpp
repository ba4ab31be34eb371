// Rollout videos: the MP4 writer's files decode (with the same ffmpeg libraries) to the frames
// and size written; a filmed episode has one frame per recorded frame plus the outcome, a
// contact sheet beside it, and a replay that does not reproduce the recording is refused.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/error.h"
#include "sim/collect.h"
#include "sim/rollout_video.h"
#include "sim/video.h"
#include "support/synthetic_episode.h"

namespace pace::sim {
namespace {

namespace fs = std::filesystem;

const fs::path dir = testing_support::scratch_dir("rollout_video");

std::vector<uint8_t> gradient(int w, int h, int k) {
  std::vector<uint8_t> rgb(static_cast<size_t>(w) * h * 3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      uint8_t* p = &rgb[(static_cast<size_t>(y) * w + x) * 3];
      p[0] = static_cast<uint8_t>(x * 4 + k), p[1] = static_cast<uint8_t>(y * 6), p[2] = static_cast<uint8_t>(k * 9);
    }
  }
  return rgb;
}

bool is_png(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  char magic[8] = {};
  f.read(magic, 8);
  return std::string(magic + 1, 3) == "PNG";
}

TEST(Mp4Writer, DecodesToTheFramesAndSizeWritten) {
  const std::string path = (dir / "gradient.mp4").string();
  {
    Mp4Writer video(path, 48, 32, 20);
    for (int k = 0; k < 25; ++k) video.add_frame(gradient(48, 32, k));
    EXPECT_FALSE(fs::exists(path));  // a temporary name until finish()
    video.finish();
    EXPECT_EQ(video.frames(), 25);
  }
  const VideoInfo info = probe_video(path);
  EXPECT_EQ(info.frames, 25);
  EXPECT_EQ(info.width, 48);
  EXPECT_EQ(info.height, 32);
  EXPECT_EQ(info.codec, "h264");
  EXPECT_NEAR(info.fps, 20.0, 1e-9);
}

TEST(Mp4Writer, BadInputIsAnErrorAndLeavesNothing) {
  const std::string path = (dir / "bad.mp4").string();
  EXPECT_THROW(Mp4Writer(path, 47, 32, 20), Error);  // 4:2:0 needs even sizes
  {
    Mp4Writer video(path, 16, 16, 20);
    EXPECT_THROW(video.add_frame(std::vector<uint8_t>(10)), Error);
    video.add_frame(gradient(16, 16, 1));
  }  // never finished
  EXPECT_FALSE(fs::exists(path));
  for (const auto& e : fs::directory_iterator(dir)) {
    EXPECT_EQ(e.path().filename().string().rfind("bad.mp4", 0), std::string::npos) << e.path();
  }
  EXPECT_THROW(probe_video((dir / "none.mp4").string()), Error);
}

// One noiseless expert episode of task 0 (a success), recorded with its obs/state.
const Episode& expert_episode() {
  static const Episode episode = [] {
    CollectOptions options;
    options.task_ids = {0};
    options.episodes_per_task = 1;
    options.first_init_state = 3;
    options.num_threads = 1;
    Episode out;
    collect_episodes(options, expert_factory(ExpertSettings{}), [&](const Episode& e) { out = e; });
    out.info.name = "demo_0";
    return out;
  }();
  return episode;
}

TEST(RolloutVideo, OneFramePerRecordedFramePlusTheOutcome) {
  const Episode& e = expert_episode();
  ASSERT_TRUE(e.info.success);
  RolloutVideoOptions options;
  options.frame_size = 32;
  options.contact_frames = 4;
  const RolloutVideo v = write_rollout_video(e, (dir / "expert.mp4").string(), options);
  EXPECT_TRUE(v.success);
  EXPECT_EQ(v.frames, e.length() + 1);
  EXPECT_EQ(v.width, 64);   // both cameras side by side
  EXPECT_GT(v.height, 32);  // the strip under them
  const VideoInfo info = probe_video(v.video);
  EXPECT_EQ(info.frames, e.length() + 1);
  EXPECT_EQ(info.width, v.width);
  EXPECT_EQ(info.height, v.height);
  ASSERT_EQ(v.contact_sheet, (dir / "expert.png").string());
  EXPECT_TRUE(is_png(v.contact_sheet));

  // A curve (a critic's C_hat) makes the strip taller; one value per recorded frame.
  VideoCurve curve;
  for (int64_t t = 0; t < e.length(); ++t) curve.values.push_back(static_cast<double>(e.length() - t));
  const RolloutVideo with_curve = write_rollout_video(e, (dir / "curve.mp4").string(), options, &curve);
  EXPECT_GT(with_curve.height, v.height);
  EXPECT_EQ(probe_video(with_curve.video).frames, e.length() + 1);
  curve.values.pop_back();
  EXPECT_THROW(write_rollout_video(e, (dir / "short_curve.mp4").string(), options, &curve), Error);
  EXPECT_FALSE(fs::exists(dir / "short_curve.mp4"));
}

TEST(RolloutVideo, AReplayThatDoesNotReproduceTheRecordingIsRefused) {
  Episode e = expert_episode();
  e.float_obs.at(kObsState).at(5, 0) += 0.01f;
  RolloutVideoOptions options;
  options.frame_size = 16;
  try {
    write_rollout_video(e, (dir / "tampered.mp4").string(), options);
    ADD_FAILURE() << "a tampered episode was filmed";
  } catch (const Error& err) {
    EXPECT_NE(std::string(err.what()).find("frame 5"), std::string::npos) << err.what();
    EXPECT_NE(std::string(err.what()).find("demo_0"), std::string::npos) << err.what();
  }
  EXPECT_FALSE(fs::exists(dir / "tampered.mp4"));
  EXPECT_FALSE(fs::exists(dir / "tampered.png"));
  Episode unknown = expert_episode();
  unknown.info.init_state = -1;
  EXPECT_THROW(write_rollout_video(unknown, (dir / "unknown.mp4").string(), options), Error);
  options.frame_size = 15;
  EXPECT_THROW(write_rollout_video(expert_episode(), (dir / "odd.mp4").string(), options), Error);
}

TEST(RolloutFilmer, OutcomesKeepTheFirstSuccessAndFailurePerTask) {
  RolloutFilmer filmer({(dir / "films").string(), VideoSelection::kOutcomes, {}, nullptr});
  for (int64_t task : {0, 1}) {
    for (bool success : {false, true, false, true}) filmer.offer(testing_support::make_episode(4, 1, success, 0, task));
  }
  EXPECT_EQ(filmer.kept(), 4u);
  RolloutFilmer all({(dir / "films").string(), VideoSelection::kAll, {}, nullptr});
  for (int i = 0; i < 3; ++i) all.offer(testing_support::make_episode(4, i, true));
  EXPECT_EQ(all.kept(), 3u);
  EXPECT_EQ(parse_video_selection("outcomes"), VideoSelection::kOutcomes);
  EXPECT_THROW(parse_video_selection("some"), Error);
}

TEST(RolloutFilmer, WritesTheKeptEpisodesNamedByTaskAndOutcome) {
  RolloutVideoOptions options;
  options.frame_size = 16;
  options.contact_frames = 0;
  RolloutFilmer filmer({(dir / "kept").string(), VideoSelection::kOutcomes, options, nullptr});
  filmer.offer(expert_episode());
  filmer.offer(expert_episode());  // a second success of the task: not kept
  const auto videos = filmer.write();
  ASSERT_EQ(videos.size(), 1u);
  EXPECT_EQ(fs::path(videos[0].video).filename().string(),
            "task0_" + expert_episode().info.task_name + "_success_0.mp4");
  EXPECT_TRUE(videos[0].contact_sheet.empty());
  EXPECT_EQ(probe_video(videos[0].video).frames, expert_episode().length() + 1);
}

}  // namespace
}  // namespace pace::sim

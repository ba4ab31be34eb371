#pragma once
// Videos of recorded episodes, the way robot-learning users judge a policy: each episode is
// replayed in the benchmark (reset to its init_state, its recorded actions applied; a
// recorded obs/state must come back bit for bit) and filmed from both cameras, agentview and
// eye-in-hand side by side, over a strip that shows
//   - the phase of every frame so far (privileged, for viewing only; one colour per phase),
//   - the outcome so far: grey while running, green once the task succeeded, red when the
//     step limit ended it,
//   - with a critic's curve (e.g. C_hat), the curve along the whole episode with a cursor.
// One MP4 (sim/video.h) per episode plus a contact sheet PNG (a few frames in a row) for
// viewers without video. Nothing here runs unless a caller asks for a video.
//
//   RolloutFilmer filmer({"videos", VideoSelection::kOutcomes, {}, nullptr});
//   ... filmer.offer(episode) from a collection's sink ...
//   std::vector<RolloutVideo> written = filmer.write();
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "data/episode.h"

namespace pace::sim {

struct RolloutVideoOptions {
  int frame_size = 128;    // each camera's square picture, even, 16..kMaxRenderSize
  int fps = 20;            // the control rate: the video plays in real time
  int contact_frames = 6;  // frames of the contact sheet, evenly spaced; 0: no sheet
};

// One video's curve under the frames (return units, one value per frame).
struct VideoCurve {
  std::vector<double> values;
  double top = 0.0;  // the strip's upper end, 0: the curve's maximum
};

struct RolloutVideo {
  std::string video;          // .mp4
  std::string contact_sheet;  // .png beside it, empty without one
  std::string episode;        // the episode's name in its store, if it had one
  int64_t task_id = -1;
  std::string task_name;
  bool success = false;
  int64_t frames = 0;  // episode length + 1: the picture after the last action shows the outcome
  int width = 0, height = 0;
};

// Films one episode into `video_path` (atomically) and its contact sheet beside it. An
// episode without init_state, of a task or step limit that is not the benchmark's, or whose
// replay does not reproduce its recorded obs/state is a pace::Error naming the episode.
RolloutVideo write_rollout_video(const Episode& episode, const std::string& video_path,
                                 const RolloutVideoOptions& options, const VideoCurve* curve = nullptr);

// Which of the offered episodes a filmer keeps.
enum class VideoSelection {
  kAll,       // every episode
  kOutcomes,  // per task the first success and the first failure offered
};
// "all" or "outcomes"; anything else is a pace::Error naming `key`.
VideoSelection parse_video_selection(const std::string& text, const std::string& key = "video");

struct VideoSettings {
  std::string dir;  // where the videos go (created); empty: no videos
  VideoSelection which = VideoSelection::kAll;
  RolloutVideoOptions render;
  // Optional: the curve of an episode (a critic's C_hat), computed when the video is written.
  std::function<VideoCurve(const Episode&)> curve;
};

// Collects the episodes to film as a collection hands them over (in its fixed order), then
// writes their videos. File names: task<id>_<task name>_<success|failure>_<n>.mp4, n counting
// the task's episodes in offer order (the trial index of an evaluation).
class RolloutFilmer {
 public:
  explicit RolloutFilmer(VideoSettings settings);
  void offer(const Episode& episode);
  // Writes every kept episode's video; the list in offer order.
  std::vector<RolloutVideo> write();
  size_t kept() const { return kept_.size(); }

 private:
  VideoSettings settings_;
  std::map<int64_t, int64_t> offered_;                 // per task
  std::map<std::pair<int64_t, bool>, bool> have_;      // (task, success) already kept
  std::vector<std::pair<std::string, Episode>> kept_;  // (file stem, episode)
};

}  // namespace pace::sim

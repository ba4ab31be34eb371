// Rollout videos: see rollout_video.h.
#include "sim/rollout_video.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "core/error.h"
#include "sim/env.h"
#include "sim/png.h"
#include "sim/replay.h"
#include "sim/tasks/tasks.h"
#include "sim/video.h"

namespace fs = std::filesystem;

namespace pace::sim {

namespace {

using Rgb = std::array<uint8_t, 3>;

constexpr Rgb kBackground = {28, 28, 32};
constexpr Rgb kUnknownPhase = {110, 110, 110};
constexpr Rgb kRunning = {90, 90, 96};
constexpr Rgb kSucceeded = {40, 180, 70};
constexpr Rgb kFailed = {210, 45, 45};
constexpr Rgb kCurvePast = {250, 210, 60};
constexpr Rgb kCurveFuture = {110, 95, 45};
constexpr Rgb kCursor = {255, 255, 255};
// One colour per phase, none of them the outcome's green or red.
constexpr std::array<Rgb, 6> kPhaseColours = {
    {{31, 119, 180}, {255, 127, 14}, {148, 103, 189}, {23, 190, 207}, {188, 189, 34}, {227, 119, 194}}};

int even(int v) { return v + (v & 1); }

// The frame's layout: both cameras side by side, then the strip's bands.
struct Layout {
  int size = 0, width = 0;
  int phase_top = 0, phase_h = 0, outcome_top = 0, outcome_h = 0, curve_top = 0, curve_h = 0, height = 0;
  Layout(int s, bool with_curve) : size(s), width(2 * s) {
    const int gap = 2;
    phase_top = s + gap;
    phase_h = even(std::max(6, s / 8));
    outcome_top = phase_top + phase_h + gap;
    outcome_h = even(std::max(4, s / 16));
    curve_top = outcome_top + outcome_h + gap;
    curve_h = with_curve ? even(std::max(16, s / 4)) : 0;
    height = even(curve_top + curve_h + (with_curve ? gap : 0));
  }
};

class Canvas {
 public:
  Canvas(int w, int h) : w_(w), h_(h), rgb_(static_cast<size_t>(w) * h * 3) { fill(0, 0, w, h, kBackground); }
  void fill(int x0, int y0, int x1, int y1, const Rgb& c) {
    x0 = std::max(x0, 0), y0 = std::max(y0, 0), x1 = std::min(x1, w_), y1 = std::min(y1, h_);
    for (int y = y0; y < y1; ++y) {
      for (int x = x0; x < x1; ++x) std::memcpy(&rgb_[(static_cast<size_t>(y) * w_ + x) * 3], c.data(), 3);
    }
  }
  void blit(const std::vector<uint8_t>& image, int size, int x0, int y0) {
    for (int y = 0; y < size; ++y) {
      std::memcpy(&rgb_[(static_cast<size_t>(y0 + y) * w_ + x0) * 3], &image[static_cast<size_t>(y) * size * 3],
                  static_cast<size_t>(size) * 3);
    }
  }
  const std::vector<uint8_t>& rgb() const { return rgb_; }

 private:
  int w_, h_;
  std::vector<uint8_t> rgb_;
};

// Picture f of n (0..n-1) at column x of a strip `width` wide.
int64_t frame_at(int x, int width, int64_t n) { return std::min<int64_t>(n - 1, static_cast<int64_t>(x) * n / width); }

Rgb phase_colour(int phase) {
  return phase < 0 ? kUnknownPhase : kPhaseColours[static_cast<size_t>(phase) % kPhaseColours.size()];
}

// The strip under picture `f` of `n`: phases of pictures 0..f, the outcome so far, the curve.
void draw_strip(Canvas& canvas, const Layout& l, int64_t f, int64_t n, const std::vector<int>& phases, bool last,
                bool success, const VideoCurve* curve, double top) {
  const int cursor = static_cast<int>(std::min<int64_t>(l.width - 1, f * l.width / n));
  for (int x = 0; x < l.width; ++x) {
    const int64_t g = frame_at(x, l.width, n);
    if (g > f) break;
    canvas.fill(x, l.phase_top, x + 1, l.phase_top + l.phase_h, phase_colour(phases[static_cast<size_t>(g)]));
  }
  // Success ends an episode, so the outcome is known at the last picture only.
  if (last) {
    canvas.fill(0, l.outcome_top, l.width, l.outcome_top + l.outcome_h, success ? kSucceeded : kFailed);
  } else {
    canvas.fill(0, l.outcome_top, cursor + 1, l.outcome_top + l.outcome_h, kRunning);
  }
  if (curve) {
    const auto& v = curve->values;
    auto y_of = [&](double value) {
      const double u = top > 0 ? std::clamp(value / top, 0.0, 1.0) : 0.0;
      return l.curve_top + static_cast<int>(std::lround((1.0 - u) * (l.curve_h - 1)));
    };
    int prev = -1;
    for (int x = 0; x < l.width; ++x) {
      const int64_t g = std::min<int64_t>(frame_at(x, l.width, n), static_cast<int64_t>(v.size()) - 1);
      const int y = y_of(v[static_cast<size_t>(g)]);
      const int y0 = prev < 0 ? y : std::min(prev, y), y1 = prev < 0 ? y : std::max(prev, y);
      // Joined columns, so that steep parts of the curve stay continuous.
      canvas.fill(x, y0, x + 1, y1 + 1, frame_at(x, l.width, n) <= f ? kCurvePast : kCurveFuture);
      prev = y;
    }
  }
  canvas.fill(cursor, l.phase_top, cursor + 1, l.height, kCursor);
}

std::string with_extension(const std::string& path, const char* ext) {
  return fs::path(path).replace_extension(ext).string();
}

std::string safe_name(const std::string& s) {
  std::string out;
  for (char c : s) out += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  return out;
}

}  // namespace

RolloutVideo write_rollout_video(const Episode& episode, const std::string& video_path,
                                 const RolloutVideoOptions& options, const VideoCurve* curve) {
  const EpisodeInfo& info = episode.info;
  const ErrorContext where{"", info.name, ""};
  const int s = options.frame_size;
  if (s < 16 || s > kMaxRenderSize || s % 2) {
    throw Error("video frame size " + std::to_string(s) + " is not even in 16.." + std::to_string(kMaxRenderSize),
                {"", "", "video_size"});
  }
  auto task = replay_task(episode, "for a video");
  const int64_t T = episode.actions.rows();
  if (curve && static_cast<int64_t>(curve->values.size()) != T) {
    throw Error(
        "the video curve has " + std::to_string(curve->values.size()) + " values for " + std::to_string(T) + " frames",
        where);
  }
  double top = 0.0;
  if (curve) {
    top = curve->top;
    for (double v : curve->values) {
      if (curve->top <= 0 && std::isfinite(v)) top = std::max(top, v);
    }
  }
  const NdArray<float>* recorded = recorded_state(episode);

  Env env(task, info.task_id);
  env.reset(info.init_state);
  const Layout layout(s, curve != nullptr);
  const int64_t n = T + 1;
  Mp4Writer video(video_path, layout.width, layout.height, options.fps);
  const int sheet_frames = static_cast<int>(std::min<int64_t>(std::max(options.contact_frames, 0), n));
  std::vector<int64_t> sheet_at;
  for (int k = 0; k < sheet_frames; ++k)
    sheet_at.push_back(sheet_frames == 1 ? n - 1 : k * (n - 1) / (sheet_frames - 1));
  std::vector<std::vector<uint8_t>> sheet;
  std::vector<int> phases;
  std::vector<uint8_t> agentview, eye_in_hand;
  for (int64_t f = 0; f < n; ++f) {
    if (f < T && recorded &&
        std::memcmp(env.observation().state.data(), recorded->row(f), kStateSize * sizeof(float)) != 0) {
      throw Error("replaying the recorded actions does not reproduce obs/state at frame " + std::to_string(f) +
                      " (not a recording of this simulator)",
                  {"", info.name, kObsState});
    }
    phases.push_back(env.phase());
    env.render("agentview", s, agentview);
    env.render("eye_in_hand", s, eye_in_hand);
    Canvas canvas(layout.width, layout.height);
    canvas.blit(agentview, s, 0, 0);
    canvas.blit(eye_in_hand, s, s, 0);
    draw_strip(canvas, layout, f, n, phases, f == T, env.success(), curve, top);
    video.add_frame(canvas.rgb());
    if (std::find(sheet_at.begin(), sheet_at.end(), f) != sheet_at.end()) sheet.push_back(canvas.rgb());
    if (f == T) break;
    if (env.done()) {
      throw Error("the replay ends at frame " + std::to_string(f) + ", before the recorded " + std::to_string(T),
                  where);
    }
    env.step(episode.actions.row(f), kActionSize);
  }
  video.finish();
  RolloutVideo out;
  out.video = video_path;
  out.episode = info.name;
  out.task_id = info.task_id;
  out.task_name = task->name();
  out.success = env.success();
  out.frames = n;
  out.width = layout.width;
  out.height = layout.height;
  if (!sheet.empty()) {
    // The chosen frames in a row, 2 background pixels apart.
    const int gap = 2, w = static_cast<int>(sheet.size()) * (layout.width + gap) - gap;
    Canvas row(w, layout.height);
    std::vector<uint8_t> rgb = row.rgb();
    for (size_t k = 0; k < sheet.size(); ++k) {
      const size_t x0 = k * static_cast<size_t>(layout.width + gap);
      for (int y = 0; y < layout.height; ++y) {
        std::memcpy(&rgb[(static_cast<size_t>(y) * w + x0) * 3], &sheet[k][static_cast<size_t>(y) * layout.width * 3],
                    static_cast<size_t>(layout.width) * 3);
      }
    }
    out.contact_sheet = with_extension(video_path, ".png");
    write_png(out.contact_sheet, w, layout.height, rgb);
  }
  return out;
}

VideoSelection parse_video_selection(const std::string& text, const std::string& key) {
  if (text == "all") return VideoSelection::kAll;
  if (text == "outcomes") return VideoSelection::kOutcomes;
  throw Error("unknown video selection '" + text + "' (valid: all, outcomes)", {"", "", key});
}

RolloutFilmer::RolloutFilmer(VideoSettings settings) : settings_(std::move(settings)) {}

void RolloutFilmer::offer(const Episode& episode) {
  const int64_t task = episode.info.task_id;
  const int64_t index = offered_[task]++;
  const bool success = episode.info.success;
  if (settings_.which == VideoSelection::kOutcomes && !have_.emplace(std::make_pair(task, success), true).second) {
    return;
  }
  const std::string stem = "task" + std::to_string(task) + "_" + safe_name(episode.info.task_name) + "_" +
                           (success ? "success" : "failure") + "_" + std::to_string(index);
  kept_.emplace_back(stem, episode);
}

std::vector<RolloutVideo> RolloutFilmer::write() {
  std::vector<RolloutVideo> out;
  if (settings_.dir.empty() || kept_.empty()) return out;
  fs::create_directories(settings_.dir);
  for (const auto& [stem, episode] : kept_) {
    const std::string path = (fs::path(settings_.dir) / (stem + ".mp4")).string();
    if (settings_.curve) {
      const VideoCurve curve = settings_.curve(episode);
      out.push_back(write_rollout_video(episode, path, settings_.render, &curve));
    } else {
      out.push_back(write_rollout_video(episode, path, settings_.render));
    }
  }
  return out;
}

}  // namespace pace::sim

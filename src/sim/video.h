#pragma once
// MP4 video (H.264, yuv420p) through the ffmpeg libraries Debian ships (libavformat,
// libavcodec with libx264, libswscale), written atomically: frames go to a temporary name
// that finish() renames onto the final path. The ffmpeg headers stay in video.cpp.
//
//   Mp4Writer video("rollout.mp4", 256, 160, 20);
//   for (...) video.add_frame(rgb);   // width*height*3 bytes, row 0 at the top
//   video.finish();
//   VideoInfo info = probe_video("rollout.mp4");   // decodes every frame
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace pace::sim {

class Mp4Writer {
 public:
  // width and height even (4:2:0 chroma), fps > 0. No H.264 encoder or an unwritable path:
  // a pace::Error naming the file.
  Mp4Writer(const std::string& path, int width, int height, int fps);
  ~Mp4Writer();  // without finish(), nothing is left at the path
  Mp4Writer(const Mp4Writer&) = delete;
  Mp4Writer& operator=(const Mp4Writer&) = delete;

  void add_frame(const std::vector<uint8_t>& rgb);
  // Flushes the encoder, writes the index and renames the file into place. At least one frame.
  void finish();
  int64_t frames() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

struct VideoInfo {
  int64_t frames = 0;  // frames decoded
  int width = 0, height = 0;
  double fps = 0.0;
  std::string codec;  // "h264"
};

// Opens a video file and decodes all of it; an unreadable file is a pace::Error naming it.
VideoInfo probe_video(const std::string& path);

}  // namespace pace::sim

// MP4 / H.264 through libavformat + libavcodec: see video.h.
#include "sim/video.h"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

#include "core/atomic_file.h"
#include "core/error.h"

namespace pace::sim {

namespace {

std::string av_message(int code) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = "";
  av_strerror(code, buf, sizeof buf);
  return buf;
}

}  // namespace

struct Mp4Writer::Impl {
  AtomicFile file;
  int width, height;
  int64_t frames = 0;
  bool finished = false;
  AVFormatContext* format = nullptr;
  AVCodecContext* codec = nullptr;
  AVStream* stream = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* packet = nullptr;
  SwsContext* scale = nullptr;

  Impl(const std::string& path, int w, int h) : file(path), width(w), height(h) {}
  ~Impl() {
    sws_freeContext(scale);
    av_packet_free(&packet);
    av_frame_free(&frame);
    avcodec_free_context(&codec);
    if (format) {
      if (format->pb) avio_closep(&format->pb);
      avformat_free_context(format);
    }
  }

  [[noreturn]] void fail(const std::string& what, int code = 0) const {
    throw Error("video: " + what + (code ? ": " + av_message(code) : std::string()), {file.final_path(), "", ""});
  }

  // Sends `f` (nullptr: flush) and writes every packet the encoder has ready.
  void encode(AVFrame* f) {
    int rc = avcodec_send_frame(codec, f);
    if (rc < 0) fail("the encoder refused a frame", rc);
    while (true) {
      rc = avcodec_receive_packet(codec, packet);
      if (rc == AVERROR(EAGAIN) || rc == AVERROR_EOF) return;
      if (rc < 0) fail("encoding failed", rc);
      // Every frame lasts one tick: without a duration the MP4 muxer gives the last frame
      // none, and readers then drop it and misreport the frame rate.
      if (packet->duration <= 0) packet->duration = 1;
      av_packet_rescale_ts(packet, codec->time_base, stream->time_base);
      packet->stream_index = stream->index;
      rc = av_interleaved_write_frame(format, packet);
      av_packet_unref(packet);
      if (rc < 0) fail("could not write a packet", rc);
    }
  }
};

Mp4Writer::Mp4Writer(const std::string& path, int width, int height, int fps)
    : impl_(std::make_unique<Impl>(path, width, height)) {
  Impl& m = *impl_;
  // libx264 reports its settings and statistics on stderr for every file; errors still
  // reach the caller through the return codes.
  av_log_set_level(AV_LOG_ERROR);
  if (width <= 0 || height <= 0 || width % 2 || height % 2) {
    m.fail("frame size " + std::to_string(width) + "x" + std::to_string(height) + " is not positive and even");
  }
  if (fps <= 0) m.fail("frames per second must be positive");
  // The temporary name has no .mp4 extension, so the container is named explicitly.
  int rc = avformat_alloc_output_context2(&m.format, nullptr, "mp4", m.file.temp_path().c_str());
  if (rc < 0 || !m.format) m.fail("no MP4 muxer in libavformat", rc);
  const AVCodec* encoder = avcodec_find_encoder_by_name("libx264");
  if (!encoder) encoder = avcodec_find_encoder(AV_CODEC_ID_H264);
  if (!encoder) m.fail("libavcodec has no H.264 encoder");
  m.stream = avformat_new_stream(m.format, nullptr);
  m.codec = avcodec_alloc_context3(encoder);
  if (!m.stream || !m.codec) m.fail("out of memory");
  m.codec->width = width;
  m.codec->height = height;
  m.codec->pix_fmt = AV_PIX_FMT_YUV420P;
  m.codec->time_base = AVRational{1, fps};
  m.codec->framerate = AVRational{fps, 1};
  m.codec->gop_size = 2 * fps;
  // No B-frames: frames leave the encoder in display order, so the file needs no edit list
  // and every reader shows all frames from the first.
  m.codec->max_b_frames = 0;
  // One encoder thread: the loop records videos beside simulation threads, and one thread
  // makes the file the same bytes on every machine.
  m.codec->thread_count = 1;
  if (m.format->oformat->flags & AVFMT_GLOBALHEADER) m.codec->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  if (m.codec->priv_data) {
    av_opt_set(m.codec->priv_data, "preset", "veryfast", 0);
    av_opt_set(m.codec->priv_data, "crf", "23", 0);
  }
  rc = avcodec_open2(m.codec, encoder, nullptr);
  if (rc < 0) m.fail("could not open the H.264 encoder", rc);
  rc = avcodec_parameters_from_context(m.stream->codecpar, m.codec);
  if (rc < 0) m.fail("could not set the stream parameters", rc);
  m.stream->time_base = m.codec->time_base;
  rc = avio_open(&m.format->pb, m.file.temp_path().c_str(), AVIO_FLAG_WRITE);
  if (rc < 0) m.fail("cannot open the file for writing", rc);
  rc = avformat_write_header(m.format, nullptr);
  if (rc < 0) m.fail("could not write the MP4 header", rc);
  m.frame = av_frame_alloc();
  m.packet = av_packet_alloc();
  if (!m.frame || !m.packet) m.fail("out of memory");
  m.frame->format = AV_PIX_FMT_YUV420P;
  m.frame->width = width;
  m.frame->height = height;
  rc = av_frame_get_buffer(m.frame, 0);
  if (rc < 0) m.fail("could not allocate a frame", rc);
  m.scale = sws_getContext(width, height, AV_PIX_FMT_RGB24, width, height, AV_PIX_FMT_YUV420P, SWS_BILINEAR, nullptr,
                           nullptr, nullptr);
  if (!m.scale) m.fail("no RGB to YUV conversion");
}

Mp4Writer::~Mp4Writer() = default;  // Impl's AtomicFile removes an unfinished file

void Mp4Writer::add_frame(const std::vector<uint8_t>& rgb) {
  Impl& m = *impl_;
  if (m.finished) m.fail("frame added after finish()");
  if (rgb.size() != static_cast<size_t>(m.width) * m.height * 3) {
    m.fail("a frame of " + std::to_string(rgb.size()) + " bytes is not " + std::to_string(m.width) + "x" +
           std::to_string(m.height) + " RGB");
  }
  int rc = av_frame_make_writable(m.frame);
  if (rc < 0) m.fail("frame buffer not writable", rc);
  const uint8_t* src[1] = {rgb.data()};
  const int stride[1] = {3 * m.width};
  sws_scale(m.scale, src, stride, 0, m.height, m.frame->data, m.frame->linesize);
  m.frame->pts = m.frames++;
  m.encode(m.frame);
}

void Mp4Writer::finish() {
  Impl& m = *impl_;
  if (m.finished) return;
  if (m.frames == 0) m.fail("a video needs at least one frame");
  m.encode(nullptr);
  int rc = av_write_trailer(m.format);
  if (rc < 0) m.fail("could not write the MP4 index", rc);
  rc = avio_closep(&m.format->pb);
  if (rc < 0) m.fail("could not close the file", rc);
  m.file.commit();
  m.finished = true;
}

int64_t Mp4Writer::frames() const { return impl_->frames; }

VideoInfo probe_video(const std::string& path) {
  av_log_set_level(AV_LOG_ERROR);
  AVFormatContext* format = nullptr;
  auto fail = [&](const std::string& what, int code) {
    if (format) avformat_close_input(&format);
    throw Error("video: " + what + (code ? ": " + av_message(code) : std::string()), {path, "", ""});
  };
  int rc = avformat_open_input(&format, path.c_str(), nullptr, nullptr);
  if (rc < 0) fail("cannot open", rc);
  rc = avformat_find_stream_info(format, nullptr);
  if (rc < 0) fail("no stream information", rc);
  const AVCodec* decoder = nullptr;
  const int index = av_find_best_stream(format, AVMEDIA_TYPE_VIDEO, -1, -1, &decoder, 0);
  if (index < 0 || !decoder) fail("no video stream", index < 0 ? index : 0);
  AVCodecContext* codec = avcodec_alloc_context3(decoder);
  AVFrame* frame = av_frame_alloc();
  AVPacket* packet = av_packet_alloc();
  VideoInfo info;
  std::string error;
  int error_code = 0;
  auto drain = [&]() {
    while ((rc = avcodec_receive_frame(codec, frame)) >= 0) {
      ++info.frames;
      info.width = frame->width;
      info.height = frame->height;
      av_frame_unref(frame);
    }
    if (rc != AVERROR(EAGAIN) && rc != AVERROR_EOF) {
      error = "decoding failed";
      error_code = rc;
    }
  };
  if (avcodec_parameters_to_context(codec, format->streams[index]->codecpar) < 0 ||
      (rc = avcodec_open2(codec, decoder, nullptr)) < 0) {
    error = "cannot open the decoder";
    error_code = rc;
  } else {
    while (error.empty() && av_read_frame(format, packet) >= 0) {
      if (packet->stream_index == index) {
        rc = avcodec_send_packet(codec, packet);
        if (rc < 0) {
          error = "the decoder refused a packet";
          error_code = rc;
        } else {
          drain();
        }
      }
      av_packet_unref(packet);
    }
    if (error.empty()) {
      avcodec_send_packet(codec, nullptr);
      drain();
    }
  }
  const AVStream* stream = format->streams[index];
  info.fps = stream->avg_frame_rate.den ? av_q2d(stream->avg_frame_rate) : 0.0;
  info.codec = decoder->name;
  av_packet_free(&packet);
  av_frame_free(&frame);
  avcodec_free_context(&codec);
  if (!error.empty()) fail(error, error_code);
  avformat_close_input(&format);
  return info;
}

}  // namespace pace::sim

#include "cli/annotate_server.h"

#include <httplib.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>

#include "cli/annotate_page.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "sim/png.h"
#include "targets/phase_annotation.h"

namespace pace::cli {

namespace {

// What the page works on. HDF5 is not thread-safe and httplib answers on a pool of threads,
// so every access goes through one mutex; the last episode read stays in memory, since a
// scrubber asks for its frames one by one.
class AnnotationSession {
 public:
  explicit AnnotationSession(AnnotateServeOptions options) : options_(std::move(options)) {
    reader_ = std::make_unique<EpisodeReader>(options_.store);
    if (std::filesystem::exists(options_.boundaries)) {
      PhaseAnnotations saved =
          resolve_episode_names(*reader_, read_phase_annotations(options_.boundaries), options_.boundaries);
      check_phase_annotations(*reader_, saved, options_.boundaries);
      for (auto& e : saved.episodes) saved_[e.episode] = std::move(e);
      loaded_from_file_ = true;
    }
  }

  std::string session_json() {
    std::lock_guard<std::mutex> lock(mutex_);
    nlohmann::json j;
    j["store"] = options_.store;
    j["boundaries"] = options_.boundaries;
    j["out"] = options_.out;
    j["episodes"] = nlohmann::json::array();
    for (const auto& info : reader_->episodes()) {
      nlohmann::json e{{"name", info.name},
                       {"frames", info.num_samples},
                       {"task_id", info.task_id},
                       {"task_name", info.task_name},
                       {"instruction", info.instruction},
                       {"success", info.success},
                       {"num_phases", info.num_phases},
                       {"origin", info.origin_file.empty() ? "" : info.origin_file + ":" + info.origin_demo}};
      e["cameras"] = nlohmann::json::array();
      for (const auto& key : reader_->obs_keys(info.name)) {
        if (key.is_image) e["cameras"].push_back(key.key);
      }
      auto saved = saved_.find(info.name);
      if (saved != saved_.end()) {
        e["first_frames"] = saved->second.first_frames;
        e["from"] = "file";
        if (saved->second.final_progress) e["final_progress"] = *saved->second.final_progress;
      } else if (!loaded_from_file_) {
        // Start from the labels the store already has (e.g. a benchmark store), if they read
        // as consecutive phases.
        ReadOptions no_images;
        no_images.images = false;
        std::vector<int64_t> first = first_frames_from_phase(reader_->read(info.name, no_images).phase);
        if (!first.empty()) {
          e["first_frames"] = first;
          e["from"] = "store";
        }
      }
      j["episodes"].push_back(e);
    }
    return j.dump();
  }

  // One camera frame as PNG; nullopt with `error` set when the request names nothing stored.
  std::optional<std::string> frame_png(const std::string& name, int64_t t, const std::string& camera,
                                       std::string& error) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!has_episode(name)) {
      error = "no episode '" + name + "'";
      return std::nullopt;
    }
    const Episode& e = episode(name);
    auto it = e.image_obs.find(camera);
    if (it == e.image_obs.end()) {
      error = name + " has no camera '" + camera + "'";
      return std::nullopt;
    }
    const NdArray<uint8_t>& images = it->second;
    if (t < 0 || t >= images.shape[0]) {
      error = "frame " + std::to_string(t) + " is outside " + name;
      return std::nullopt;
    }
    const int64_t h = images.shape[1], w = images.shape[2];
    const size_t frame_bytes = static_cast<size_t>(h * w * 3);
    std::vector<uint8_t> rgb(images.values.begin() + static_cast<std::ptrdiff_t>(t * frame_bytes),
                             images.values.begin() + static_cast<std::ptrdiff_t>((t + 1) * frame_bytes));
    std::vector<uint8_t> png = sim::encode_png(static_cast<int>(w), static_cast<int>(h), rgb);
    return std::string(png.begin(), png.end());
  }

  // A low-dimensional signal to plot where an episode has no camera: obs/proprio, else
  // obs/state, at most 8 columns.
  std::optional<std::string> signal_json(const std::string& name, std::string& error) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!has_episode(name)) {
      error = "no episode '" + name + "'";
      return std::nullopt;
    }
    const Episode& e = episode(name);
    nlohmann::json j{{"key", ""}, {"values", nlohmann::json::array()}};
    for (const char* key : {kObsProprio, kObsState}) {
      auto it = e.float_obs.find(key);
      if (it == e.float_obs.end()) continue;
      const NdArray<float>& a = it->second;
      const int64_t cols = std::min<int64_t>(8, a.row_size());
      j["key"] = std::string("obs/") + key;
      for (int64_t t = 0; t < a.rows(); ++t) {
        std::vector<float> row(a.values.begin() + t * a.row_size(), a.values.begin() + t * a.row_size() + cols);
        j["values"].push_back(row);
      }
      break;
    }
    return j.dump();
  }

  // Checks and saves the page's boundaries; with write_store also writes the store. Throws
  // pace::Error (one line for the page) on bad boundaries, before anything is written.
  std::string save(const std::string& body) {
    std::lock_guard<std::mutex> lock(mutex_);
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(body);
    } catch (const std::exception& e) {
      throw Error(std::string("invalid JSON from the page: ") + e.what());
    }
    const bool write_store = j.is_object() && j.value("write_store", false);
    if (j.is_object()) j.erase("write_store");
    PhaseAnnotations annotations = parse_phase_annotations_json(j.dump(), "page");
    check_phase_annotations(*reader_, annotations, "page");
    write_phase_annotations(options_.boundaries, annotations);
    saved_.clear();
    for (const auto& e : annotations.episodes) saved_[e.episode] = e;
    loaded_from_file_ = true;
    std::string message =
        "saved " + std::to_string(annotations.episodes.size()) + " episode(s) to " + options_.boundaries;
    if (write_store) {
      // Drop our handle and cache first: when out is the store itself, it is replaced.
      cache_.reset();
      reader_.reset();
      std::optional<Error> failure;
      AnnotateResult result;
      try {
        result = annotate_store(options_.store, annotations, options_.boundaries, options_.out);
      } catch (const Error& e) {
        failure = e;
      }
      reader_ = std::make_unique<EpisodeReader>(options_.store);
      if (failure) throw *failure;
      message += "; wrote " + std::to_string(result.episodes_annotated) + " annotated episode(s) into " + options_.out;
    }
    return message;
  }

 private:
  bool has_episode(const std::string& name) const {
    const auto& all = reader_->episodes();
    return std::any_of(all.begin(), all.end(), [&](const EpisodeInfo& i) { return i.name == name; });
  }
  const Episode& episode(const std::string& name) {
    if (!cache_ || cache_->info.name != name) cache_ = std::make_unique<Episode>(reader_->read(name));
    return *cache_;
  }

  AnnotateServeOptions options_;
  std::mutex mutex_;
  std::unique_ptr<EpisodeReader> reader_;
  std::unique_ptr<Episode> cache_;
  std::map<std::string, EpisodeBoundaries> saved_;
  bool loaded_from_file_ = false;
};

void send_error(httplib::Response& res, int status, const std::string& message) {
  res.status = status;
  res.set_content(nlohmann::json{{"error", message}}.dump(), "application/json");
}

}  // namespace

void serve_annotation_page(const AnnotateServeOptions& options) {
  // Everything the page could fail on at start (a bad store, a saved file that no longer
  // fits it) is one error line before the server listens.
  auto session = std::make_shared<AnnotationSession>(options);
  httplib::Server server;
  server.Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_content(kAnnotatePage, "text/html; charset=utf-8");
  });
  server.Get("/api/session", [session](const httplib::Request&, httplib::Response& res) {
    res.set_content(session->session_json(), "application/json");
  });
  server.Get("/api/frame", [session](const httplib::Request& req, httplib::Response& res) {
    int64_t t = -1;
    try {
      t = std::stoll(req.get_param_value("t"));
    } catch (const std::exception&) {
      return send_error(res, 400, "t must be a frame index");
    }
    std::string error;
    auto png = session->frame_png(req.get_param_value("episode"), t, req.get_param_value("camera"), error);
    if (!png) return send_error(res, 404, error);
    res.set_header("Cache-Control", "max-age=3600");
    res.set_content(*png, "image/png");
  });
  server.Get("/api/signal", [session](const httplib::Request& req, httplib::Response& res) {
    std::string error;
    auto json = session->signal_json(req.get_param_value("episode"), error);
    if (!json) return send_error(res, 404, error);
    res.set_content(*json, "application/json");
  });
  server.Post("/api/save", [session](const httplib::Request& req, httplib::Response& res) {
    try {
      res.set_content(nlohmann::json{{"message", session->save(req.body)}}.dump(), "application/json");
    } catch (const std::exception& e) {
      send_error(res, 400, e.what());
    }
  });
  server.Post("/api/quit", [&server](const httplib::Request&, httplib::Response& res) {
    res.set_content(nlohmann::json{{"message", "stopped"}}.dump(), "application/json");
    server.stop();
  });
  // Loopback only: the page reads and writes the user's files.
  const std::string host = "127.0.0.1";
  int port = options.port;
  if (port == 0) {
    port = server.bind_to_any_port(host);
    if (port < 0) throw Error("cannot bind any port on " + host, {"", "", "--port"});
  } else if (!server.bind_to_port(host, port)) {
    throw Error("cannot listen on " + host + ":" + std::to_string(port) + " (in use?)", {"", "", "--port"});
  }
  std::printf("annotating %s: open http://%s:%d/ (saves to %s; 'write store' writes %s; Quit on the page stops)\n",
              options.store.c_str(), host.c_str(), port, options.boundaries.c_str(), options.out.c_str());
  std::fflush(stdout);
  server.listen_after_bind();
}

}  // namespace pace::cli

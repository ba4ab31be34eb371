#include "cli/annotate_server.h"

#include <arpa/inet.h>
#include <httplib.h>
#include <netinet/in.h>
#include <sys/random.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>

#include "cli/annotate_page.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "sim/png.h"
#include "targets/phase_annotation.h"

namespace pace::cli {

namespace {

// The most a request body may hold: the page's boundaries JSON is a few KiB even for
// thousands of episodes.
constexpr size_t kMaxBodyBytes = size_t{8} << 20;

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

// The boundaries file's format, by its extension (as targets/phase_annotation.h writes it).
bool is_json_path(const std::string& path) {
  return lower(std::filesystem::path(path).extension().string()) == ".json";
}
bool is_boundaries_path(const std::string& path) {
  const std::string ext = lower(std::filesystem::path(path).extension().string());
  return ext == ".csv" || ext == ".json";
}

// What the page works on. HDF5 is not thread-safe and httplib answers on a pool of threads,
// so every access goes through one mutex; the last episode read stays in memory, since a
// scrubber asks for its frames one by one.
class AnnotationSession {
 public:
  explicit AnnotationSession(AnnotateServeOptions options) : options_(std::move(options)) {
    if (!is_boundaries_path(options_.boundaries)) {
      throw Error("the boundaries file must end in .csv or .json", {options_.boundaries, "", "--boundaries"});
    }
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

  // Checks the page's boundaries, then saves them and, with write_store, writes the store:
  // both or neither. Throws pace::Error (one line for the page) before anything is written.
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
    // The boundaries go to their temporary file first (a full disk or a closed directory
    // fails here, with nothing replaced), the store is written (atomically, by
    // annotate_store), and only then is the boundaries file renamed into place.
    AtomicFile boundaries_file(options_.boundaries);
    boundaries_file.write_all(is_json_path(options_.boundaries) ? phase_annotations_to_json(annotations)
                                                                : phase_annotations_to_csv(annotations),
                              "the boundaries file");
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
      if (failure) throw *failure;  // the temporary boundaries file goes with boundaries_file
      message += "; wrote " + std::to_string(result.episodes_annotated) + " annotated episode(s) into " + options_.out;
    }
    boundaries_file.commit();
    saved_.clear();
    for (const auto& e : annotations.episodes) saved_[e.episode] = e;
    loaded_from_file_ = true;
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

// The per-run secret of the page's address: 32 bytes (256 bits) from the kernel's random
// source (getrandom(2), the pool behind /dev/urandom), in hex.
std::string random_token() {
  unsigned char bytes[32];
  size_t got = 0;
  while (got < sizeof bytes) {
    const ssize_t n = ::getrandom(bytes + got, sizeof bytes - got, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0)
      throw Error(std::string("cannot read the system's random source for the page's token: ") + std::strerror(errno));
    got += static_cast<size_t>(n);
  }
  static const char* digits = "0123456789abcdef";
  std::string token;
  for (unsigned char b : bytes) {
    token.push_back(digits[b >> 4]);
    token.push_back(digits[b & 15]);
  }
  return token;
}

// Equal strings, in a time that depends on their length alone (the length is no secret), so
// that the time of a refusal does not tell how much of a guess was right.
bool same_secret(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  volatile unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff = diff | static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

// What every request must show before it is routed. Another web page open in the user's
// browser can send requests to 127.0.0.1 (a text/plain POST needs no CORS preflight), and a
// DNS-rebinding page can send them under its own host name: the token keeps out whoever did
// not read the printed address, the Host check the rebinding page, the Content-Type and
// Origin checks a cross-origin POST.
class RequestPolicy {
 public:
  RequestPolicy(std::string token, int port) : token_(std::move(token)), port_(port) {}

  // nullopt when `req` may go on; else the status to refuse it with and the reason.
  std::optional<std::pair<int, std::string>> refusal(const httplib::Request& req) const {
    auto refuse = [](int status, std::string why) { return std::make_optional(std::make_pair(status, why)); };
    if (req.get_header_value_count("Host") != 1 || !is_own_host(lower(req.get_header_value("Host")))) {
      return refuse(
          403, "the Host header must be 127.0.0.1:" + std::to_string(port_) + " or localhost:" + std::to_string(port_));
    }
    const std::string token =
        req.has_header("X-Pace-Token") ? req.get_header_value("X-Pace-Token") : req.get_param_value("token");
    if (!same_secret(token, token_)) {
      return refuse(403, "missing or wrong token: open the address `pace data annotate --serve` printed");
    }
    // httplib limits a body by its Content-Length alone, and inflates a compressed one: a body
    // must say its length, uncompressed.
    if (req.has_header("Transfer-Encoding") || req.has_header("Content-Encoding")) {
      return refuse(403, "a request body must come uncompressed, with a Content-Length");
    }
    const std::string length = req.get_header_value("Content-Length");
    if (req.get_header_value_count("Content-Length") > 1 ||
        !std::all_of(length.begin(), length.end(), [](unsigned char c) { return std::isdigit(c); })) {
      return refuse(403, "the Content-Length must be a number");
    }
    if (length.size() > 12 || (!length.empty() && std::stoull(length) > kMaxBodyBytes)) {
      return refuse(413, "a request body may hold at most " + std::to_string(kMaxBodyBytes >> 20) + " MiB");
    }
    if (req.method == "GET") {
      if (!length.empty() && std::stoull(length) != 0) return refuse(403, "a GET carries no body");
      return std::nullopt;
    }
    if (req.method != "POST") return refuse(403, "only GET and POST are served");
    if (length.empty()) return refuse(403, "a POST must carry a Content-Length");
    if (req.has_header("Origin") && !is_own_origin(lower(req.get_header_value("Origin")))) {
      return refuse(403, "a POST from another origin (" + req.get_header_value("Origin") + ") is not accepted");
    }
    std::string type = lower(req.get_header_value("Content-Type"));
    type = type.substr(0, type.find(';'));
    type.erase(std::remove_if(type.begin(), type.end(), [](unsigned char c) { return std::isspace(c); }), type.end());
    if (type != "application/json") return refuse(403, "a POST must be Content-Type: application/json");
    return std::nullopt;
  }

 private:
  bool is_own_host(const std::string& host) const {
    const std::string port = std::to_string(port_);
    return host == "127.0.0.1:" + port || host == "localhost:" + port ||
           (port_ == 80 && (host == "127.0.0.1" || host == "localhost"));
  }
  bool is_own_origin(const std::string& origin) const {
    return origin.rfind("http://", 0) == 0 && is_own_host(origin.substr(7));
  }

  std::string token_;
  int port_;
};

// The reason a port on `host` cannot be bound, asked of the kernel (httplib says only that
// it failed).
std::string bind_failure(const std::string& host, int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return std::strerror(errno);
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, host.c_str(), &addr.sin_addr);
  const int error = ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 ? 0 : errno;
  ::close(fd);
  if (error == EADDRINUSE) return "the port is already in use";
  return error == 0 ? "the port could not be bound" : std::strerror(error);
}

}  // namespace

void serve_annotation_page(const AnnotateServeOptions& options) {
  // Everything the page could fail on at start (a bad store, a saved file that no longer
  // fits it) is one error line before the server listens.
  auto session = std::make_shared<AnnotationSession>(options);
  httplib::Server server;
  // httplib sets SO_REUSEPORT, with which a second server (or any program of this user) could
  // bind the same port and take the page's requests; SO_REUSEADDR alone refuses a port in use.
  server.set_socket_options([](socket_t sock) {
    const int one = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  });
  server.set_payload_max_length(kMaxBodyBytes);
  // Loopback only: the page reads and writes the user's files.
  const std::string host = "127.0.0.1";
  int port = options.port;
  if (port == 0) {
    port = server.bind_to_any_port(host);
    if (port < 0) throw Error("cannot bind any port on " + host, {"", "", "--port"});
  } else if (!server.bind_to_port(host, port)) {
    throw Error("cannot listen on " + host + ":" + std::to_string(port) + ": " + bind_failure(host, port) +
                    " (choose another, or 0 for any free port)",
                {"", "", "--port"});
  }
  const std::string token = random_token();
  auto policy = std::make_shared<RequestPolicy>(token, port);
  server.set_pre_routing_handler([policy](const httplib::Request& req, httplib::Response& res) {
    // Nothing the page loads may be framed by, or leak its address to, another page.
    res.set_header("X-Frame-Options", "DENY");
    res.set_header("Referrer-Policy", "no-referrer");
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_header("Cache-Control", "no-store");
    if (auto refused = policy->refusal(req)) {
      // The body of a refused POST is never read: the connection must not be reused.
      res.set_header("Connection", "close");
      send_error(res, refused->first, refused->second);
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });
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
    res.headers.erase("Cache-Control");  // frames do not change while the server runs
    res.set_header("Cache-Control", "private, max-age=3600");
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
  std::printf(
      "annotating %s: open http://%s:%d/?token=%s (this machine only; saves to %s; 'write store' writes %s; Quit "
      "on the page stops)\n",
      options.store.c_str(), host.c_str(), port, token.c_str(), options.boundaries.c_str(), options.out.c_str());
  std::fflush(stdout);
  server.listen_after_bind();
}

}  // namespace pace::cli

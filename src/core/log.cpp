#include "core/log.h"
#include "core/log_file.h"

#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>

#include <algorithm>
#include <mutex>

#include "core/error.h"

namespace pace {

namespace {
std::shared_ptr<spdlog::logger> make_logger() {
  auto logger = spdlog::stderr_color_mt("pace");
  logger->set_pattern("[%H:%M:%S] %^%l%$ %v");
  return logger;
}
}  // namespace

spdlog::logger& log() {
  static std::shared_ptr<spdlog::logger> logger = make_logger();
  return *logger;
}

void set_log_level(const std::string& level) {
  auto parsed = spdlog::level::from_str(level);
  if (parsed == spdlog::level::off && level != "off") {
    throw Error("unknown log level '" + level + "' (trace, debug, info, warn, error, off)");
  }
  log().set_level(parsed);
}

void add_log_file(const std::string& path) {
  auto sink = std::make_shared<spdlog::sinks::basic_file_sink_mt>(path, false);
  sink->set_pattern("[%Y-%m-%d %H:%M:%S.%e] %l %v");
  log().sinks().push_back(sink);
}

ScopedLogFile::ScopedLogFile(std::string path) : path_(std::move(path)) {
  if (!path_.empty()) add_log_file(path_);
}

ScopedLogFile::~ScopedLogFile() {
  if (path_.empty()) return;
  auto& sinks = log().sinks();
  sinks.erase(std::remove_if(sinks.begin(), sinks.end(),
                             [&](const spdlog::sink_ptr& s) {
                               auto* file = dynamic_cast<spdlog::sinks::basic_file_sink_mt*>(s.get());
                               return file && file->filename() == path_;
                             }),
              sinks.end());
}

}  // namespace pace

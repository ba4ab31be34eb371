#pragma once
// Logging through spdlog. One named logger "pace" on stderr; a run folder can add a file sink.
#include <spdlog/spdlog.h>

#include <string>

namespace pace {

// Returns the project logger, creating it on first use.
spdlog::logger& log();
// Sets the level from a name: trace, debug, info, warn, error, off.
void set_log_level(const std::string& level);
// Also writes the log to `path` (appending), e.g. runs/<name>/pace.log.
void add_log_file(const std::string& path);

}  // namespace pace

#pragma once
// The log written to a run folder's file for a scope (core/log.h's add_log_file, removed when
// the scope ends): a process that runs several run folders one after another (`pace study`)
// keeps each folder's log to its own lines.
#include <string>

namespace pace {

class ScopedLogFile {
 public:
  explicit ScopedLogFile(std::string path);  // "": no file
  ~ScopedLogFile();
  ScopedLogFile(const ScopedLogFile&) = delete;
  ScopedLogFile& operator=(const ScopedLogFile&) = delete;

 private:
  std::string path_;
};

}  // namespace pace

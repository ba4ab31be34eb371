#pragma once
// The readers take paths, so each input is written to one scratch file per harness process.
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "core/error.h"
#include "data/hdf5_guard.h"

namespace pace::fuzz {

inline const std::string& write_input(const uint8_t* data, size_t size, const char* name) {
  static const std::string path = [name] {
    auto dir = std::filesystem::temp_directory_path() / ("pace_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    return (dir / name).string();
  }();
  // The reader remembers files that passed by inode, size and mtime; a rewrite within one
  // clock tick could look unchanged.
  pace::hdf5::forget_checked_files();
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f || std::fwrite(data, 1, size, f) != size || std::fclose(f) != 0) std::abort();
  return path;
}

}  // namespace pace::fuzz

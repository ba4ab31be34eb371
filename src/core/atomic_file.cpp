#include "core/atomic_file.h"

#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.h"

namespace pace {

namespace {
std::atomic<unsigned> temp_counter{0};
}

AtomicFile::AtomicFile(std::string final_path) : final_path_(std::move(final_path)) {
  namespace fs = std::filesystem;
  fs::path parent = fs::path(final_path_).parent_path();
  if (!parent.empty() && !fs::exists(parent)) fs::create_directories(parent);
  temp_path_ = final_path_ + ".tmp." + std::to_string(::getpid()) + "." +
               std::to_string(temp_counter.fetch_add(1));
}

AtomicFile::~AtomicFile() {
  if (!committed_) std::remove(temp_path_.c_str());
}

void AtomicFile::commit() {
  if (std::rename(temp_path_.c_str(), final_path_.c_str()) != 0) {
    throw Error("cannot rename temporary file into place", {final_path_, "", ""});
  }
  committed_ = true;
}

void write_text_file_atomically(const std::string& path, const std::string& contents) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path(), std::ios::binary);
    if (!out) throw Error("cannot open for writing", {path, "", ""});
    out << contents;
    out.flush();
    if (!out) throw Error("write failed", {path, "", ""});
  }
  file.commit();
}

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot open file", {path, "", ""});
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

}  // namespace pace

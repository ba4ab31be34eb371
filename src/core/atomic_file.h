#pragma once
// Every file the program writes goes to a temporary name next to its final path and is
// renamed when complete, so a crash never leaves a half-written file under a real name.
#include <string>

namespace pace {

class AtomicFile {
 public:
  // Reserves a temporary path "<final>.tmp.<pid>.<n>" in the same directory.
  explicit AtomicFile(std::string final_path);
  ~AtomicFile();  // removes the temporary file unless commit() succeeded
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  const std::string& temp_path() const { return temp_path_; }
  const std::string& final_path() const { return final_path_; }
  // Writes `bytes` as the whole temporary file with write(2) and closes it, so that a full
  // disk is seen here, with its errno: a pace::Error naming the final path, e.g. "no space
  // left on device: the checkpoint was not written (...)". `what`: "the checkpoint".
  void write_all(const std::string& bytes, const std::string& what);
  // Renames the temporary file onto the final path (atomic on POSIX within a filesystem).
  void commit();
  bool committed() const { return committed_; }

 private:
  std::string final_path_;
  std::string temp_path_;
  bool committed_ = false;
};

// A failed write's errno in words, e.g. "no space left on device".
std::string describe_write_error(int error);
// The error for an output that could not be written: "<path>: <cause>: <what> was not
// written (a previous file under this name is unchanged)".
[[noreturn]] void throw_write_error(int error, const std::string& path, const std::string& what);

// Writes a whole text file atomically.
void write_text_file_atomically(const std::string& path, const std::string& contents);
std::string read_text_file(const std::string& path);

}  // namespace pace

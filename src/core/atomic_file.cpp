#include "core/atomic_file.h"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.h"

namespace pace {

namespace {
std::atomic<unsigned> temp_counter{0};

// A writer killed with SIGKILL leaves its "<final>.tmp.<pid>.<n>" behind (never the final
// name). The next writer of the same path removes those whose process is gone.
void remove_stale_temporaries(const std::filesystem::path& final_path) {
  namespace fs = std::filesystem;
  const std::string prefix = final_path.filename().string() + ".tmp.";
  fs::path dir = final_path.parent_path();
  if (dir.empty()) dir = ".";
  std::error_code error;
  for (fs::directory_iterator it(dir, error), end; !error && it != end; it.increment(error)) {
    const std::string name = it->path().filename().string();
    if (name.rfind(prefix, 0) != 0) continue;
    const std::string rest = name.substr(prefix.size());
    const size_t dot = rest.find('.');
    if (dot == 0 || dot == std::string::npos) continue;
    if (rest.find_first_not_of("0123456789") != dot) continue;
    const long pid = std::strtol(rest.substr(0, dot).c_str(), nullptr, 10);
    if (pid <= 0 || pid == ::getpid()) continue;
    if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) {
      std::error_code ignored;
      fs::remove(it->path(), ignored);
    }
  }
}
}  // namespace

AtomicFile::AtomicFile(std::string final_path) : final_path_(std::move(final_path)) {
  namespace fs = std::filesystem;
  fs::path parent = fs::path(final_path_).parent_path();
  std::error_code error;
  if (!parent.empty() && !fs::exists(parent)) fs::create_directories(parent, error);
  if (error) throw Error("cannot create the output folder: " + error.message(), {final_path_, "", ""});
  // Said plainly here, rather than later as an HDF5 or LibTorch failure to create a file.
  if (::access(parent.empty() ? "." : parent.c_str(), W_OK) != 0) {
    throw Error(std::string("cannot write into the output folder: ") + std::strerror(errno), {final_path_, "", ""});
  }
  remove_stale_temporaries(final_path_);
  temp_path_ = final_path_ + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(temp_counter.fetch_add(1));
}

AtomicFile::~AtomicFile() {
  if (!committed_) std::remove(temp_path_.c_str());
}

void AtomicFile::commit() {
  if (std::rename(temp_path_.c_str(), final_path_.c_str()) != 0) {
    throw Error(std::string("cannot rename temporary file into place: ") + std::strerror(errno), {final_path_, "", ""});
  }
  committed_ = true;
}

void AtomicFile::write_all(const std::string& bytes, const std::string& what) {
  const int fd = ::open(temp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd < 0) throw Error(std::string("cannot create the file: ") + std::strerror(errno), {final_path_, "", ""});
  const char* data = bytes.data();
  size_t left = bytes.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, data, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int error = n < 0 ? errno : ENOSPC;
      ::close(fd);
      throw_write_error(error, final_path_, what);
    }
    data += n;
    left -= static_cast<size_t>(n);
  }
  // Network filesystems may report a failed write only when the file is closed.
  if (::close(fd) != 0) throw_write_error(errno, final_path_, what);
}

std::string describe_write_error(int error) {
  if (error == ENOSPC) return "no space left on device";
  if (error == EDQUOT) return "disk quota exceeded";
  return std::string("write failed: ") + std::strerror(error);
}

void throw_write_error(int error, const std::string& path, const std::string& what) {
  throw Error(describe_write_error(error) + ": " + what + " was not written (a previous file under this name is unchanged)",
              {path, "", ""});
}

void write_text_file_atomically(const std::string& path, const std::string& contents) {
  AtomicFile file(path);
  file.write_all(contents, "the file");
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

#include "core/child_process.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <new>

namespace pace {

namespace {

// The child's report: one tag byte, then NUL-separated fields. A child that ends without a
// complete report (a signal, a sanitizer, exit() from inside a library) counts as crashed.
constexpr char kTagOk = 'K';
constexpr char kTagError = 'E';

void write_all(int fd, const std::string& bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return;
    done += static_cast<size_t>(n);
  }
}

void limit_address_space(int64_t extra_bytes) {
  if (extra_bytes <= 0) return;
  std::FILE* statm = std::fopen("/proc/self/statm", "r");
  if (!statm) return;
  unsigned long pages = 0;
  int got = std::fscanf(statm, "%lu", &pages);
  std::fclose(statm);
  if (got != 1) return;
  rlimit limit;
  limit.rlim_cur = limit.rlim_max =
      static_cast<rlim_t>(pages) * static_cast<rlim_t>(::sysconf(_SC_PAGESIZE)) + static_cast<rlim_t>(extra_bytes);
  ::setrlimit(RLIMIT_AS, &limit);
}

[[noreturn]] void child_main(int fd, const std::function<void()>& work, const ChildLimits& limits) {
  // A crash must end the child, not run a handler the parent installed (a fuzzer's, a
  // sanitizer's): the parent reads the signal from the exit status.
  for (int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) std::signal(sig, SIG_DFL);
  // The child speaks only through the pipe: a library's or a sanitizer's report of the
  // failure it contains is not the program's output.
  const int null = ::open("/dev/null", O_WRONLY);
  if (null >= 0) {
    ::dup2(null, STDOUT_FILENO);
    ::dup2(null, STDERR_FILENO);
    ::close(null);
  }
  limit_address_space(limits.extra_address_space_bytes);
  std::string report;
  int code = 0;
  try {
    work();
    report.assign(1, kTagOk);
  } catch (const Error& e) {
    report.assign(1, kTagError);
    report += e.message() + '\0' + e.context().file + '\0' + e.context().episode + '\0' + e.context().key;
    code = 1;
  } catch (const std::bad_alloc&) {
    report.assign(1, kTagError);
    report += std::string("ran out of memory") + '\0' + '\0' + '\0';
    code = 1;
  } catch (const std::exception& e) {
    report.assign(1, kTagError);
    report += std::string(e.what()) + '\0' + '\0' + '\0';
    code = 1;
  } catch (...) {
    report.assign(1, kTagError);
    report += std::string("unexpected exception") + '\0' + '\0' + '\0';
    code = 1;
  }
  write_all(fd, report);
  ::close(fd);
  ::_exit(code);
}

ChildOutcome parse_report(const std::string& report, int status) {
  ChildOutcome outcome;
  if (WIFSIGNALED(status)) {
    outcome.status = ChildOutcome::Status::kCrashed;
    outcome.signal = WTERMSIG(status);
    return outcome;
  }
  const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  if (code == 0 && report.size() == 1 && report[0] == kTagOk) return outcome;
  if (code == 1 && !report.empty() && report[0] == kTagError) {
    std::string fields[4];
    size_t field = 0;
    for (size_t i = 1; i < report.size() && field < 4; ++i) {
      if (report[i] == '\0') {
        ++field;
      } else {
        fields[field] += report[i];
      }
    }
    if (field == 3) {
      outcome.status = ChildOutcome::Status::kError;
      outcome.message = fields[0];
      outcome.context = {fields[1], fields[2], fields[3]};
      return outcome;
    }
  }
  outcome.status = ChildOutcome::Status::kCrashed;
  return outcome;
}

}  // namespace

ChildOutcome run_in_child(const std::function<void()>& work, const ChildLimits& limits) {
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) throw Error(std::string("cannot create a pipe: ") + std::strerror(errno));
  std::fflush(nullptr);  // nothing buffered in the parent is written twice
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int err = errno;
    ::close(fds[0]);
    ::close(fds[1]);
    throw Error(std::string("cannot start a child process: ") + std::strerror(err));
  }
  if (pid == 0) {
    ::close(fds[0]);
    child_main(fds[1], work, limits);
  }
  ::close(fds[1]);
  using Clock = std::chrono::steady_clock;
  const auto deadline =
      Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(limits.timeout_s));
  std::string report;
  bool eof = false;
  while (!eof) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
    if (left <= 0) break;
    pollfd p{fds[0], POLLIN, 0};
    int ready = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, 1000)));
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) continue;
    char buffer[4096];
    ssize_t n = ::read(fds[0], buffer, sizeof buffer);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      eof = true;
    } else {
      report.append(buffer, static_cast<size_t>(n));
    }
  }
  ::close(fds[0]);
  int status = 0;
  pid_t waited = 0;
  if (!eof) {
    // Out of time, unless it exited just now (a child of another thread may hold the pipe).
    do {
      waited = ::waitpid(pid, &status, WNOHANG);
    } while (waited < 0 && errno == EINTR);
    if (waited != pid) {
      ::kill(pid, SIGKILL);
      while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
      }
      ChildOutcome outcome;
      outcome.status = ChildOutcome::Status::kTimedOut;
      return outcome;
    }
  } else {
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
  }
  return parse_report(report, status);
}

}  // namespace pace

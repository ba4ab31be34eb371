#pragma once
// Processes of a multi-rank test: a free port, a pace process started in the background with
// variables added, waiting for it with a limit, and the ranks of a `pace launch`.
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>

#include "support/run_command.h"

namespace pace::testing_support {

// A port no one listens on now (the kernel's pick for port 0).
inline int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  return ntohs(addr.sin_port);
}

// `binary args` started with `env` added, stdout and stderr to `log`; returns its pid.
inline pid_t spawn(const std::string& binary, const std::map<std::string, std::string>& env, const std::string& args,
                   const std::string& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    for (const auto& [k, v] : env) ::setenv(k.c_str(), v.c_str(), 1);
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    ::execl("/bin/sh", "sh", "-c", ("exec " + binary + " " + args).c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return pid;
}

// Waits for `pid` up to `limit_s`; returns its exit code (-1: killed by a signal, or still
// running at the limit, then killed).
inline int wait_for(pid_t pid, double limit_s, double* elapsed_s = nullptr) {
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  int status = 0;
  while (true) {
    if (::waitpid(pid, &status, WNOHANG) == pid) break;
    if (std::chrono::duration<double>(Clock::now() - start).count() > limit_s) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      if (elapsed_s) *elapsed_s = limit_s;
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (elapsed_s) *elapsed_s = std::chrono::duration<double>(Clock::now() - start).count();
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

inline std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// SIGKILL to the children of the launcher `launcher` whose environment says RANK=<rank>
// (rank < 0: every child).
inline void kill_launched_rank(pid_t launcher, int rank) {
  const std::string match =
      rank < 0 ? "true" : "tr '\\0' '\\n' < /proc/$p/environ | grep -qx RANK=" + std::to_string(rank);
  run_command("for p in $(pgrep -P " + std::to_string(launcher) + "); do if " + match + "; then kill -9 $p; fi; done");
}

}  // namespace pace::testing_support

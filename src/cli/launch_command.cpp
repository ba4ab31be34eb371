// `pace launch --nproc N -- <pace command>`: N local processes of one pace command with the
// variables torchrun sets (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT), the
// one-machine counterpart of torchrun or `srun`. It only starts and watches: the ranks find
// each other and fail on their own (src/dist/), so a job runs the same under any launcher.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "cli/commands.h"
#include "core/error.h"
#include "dist/environment.h"

namespace pace::cli {

namespace {

struct LaunchArgs {
  int nproc = 0;
  int master_port = dist::kDefaultMasterPort;
  double timeout_s = dist::kDefaultTimeoutS;
  std::vector<std::string> command;
};

// The children, for the signal handler: an interrupted launcher passes the signal on rather
// than leaving N orphans holding the port.
std::vector<pid_t> g_children;  // written before the handler is installed, read only there

void forward_signal(int sig) {
  for (pid_t pid : g_children) ::kill(pid, sig);
  ::signal(sig, SIG_DFL);
  ::raise(sig);
}

std::string describe_status(int status) {
  if (WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    return std::string("was killed by signal ") + std::to_string(sig) + " (" + ::strsignal(sig) + ")";
  }
  return "exited with code " + std::to_string(WEXITSTATUS(status));
}

int exit_code_of(int status) { return WIFSIGNALED(status) ? 128 + WTERMSIG(status) : WEXITSTATUS(status); }

[[noreturn]] void exec_rank(const LaunchArgs& a, int rank) {
  ::setenv("RANK", std::to_string(rank).c_str(), 1);
  ::setenv("LOCAL_RANK", std::to_string(rank).c_str(), 1);
  ::setenv("WORLD_SIZE", std::to_string(a.nproc).c_str(), 1);
  ::setenv("MASTER_ADDR", "127.0.0.1", 1);
  ::setenv("MASTER_PORT", std::to_string(a.master_port).c_str(), 1);
  char timeout[32];
  std::snprintf(timeout, sizeof timeout, "%g", a.timeout_s);
  ::setenv("PACE_DIST_TIMEOUT_S", timeout, 1);
  std::vector<std::string> words{"pace"};
  words.insert(words.end(), a.command.begin(), a.command.end());
  std::vector<char*> argv;
  for (auto& w : words) argv.push_back(w.data());
  argv.push_back(nullptr);
  ::execv("/proc/self/exe", argv.data());
  std::fprintf(stderr, "pace launch: rank %d could not start: %s\n", rank, std::strerror(errno));
  ::_exit(127);
}

int launch(const LaunchArgs& a) {
  if (a.nproc < 1) throw Error("must be at least 1", {"", "", "--nproc"});
  if (a.master_port < 1 || a.master_port > 65535) throw Error("must be in [1, 65535]", {"", "", "--master-port"});
  if (!(a.timeout_s > 0.0)) throw Error("must be a positive number of seconds", {"", "", "--timeout"});
  if (a.command.empty()) throw Error("no command to launch: pace launch --nproc N -- <pace command>");
  if (a.command.front() == "launch") throw Error("pace launch cannot launch itself");
  std::fflush(nullptr);
  for (int rank = 0; rank < a.nproc; ++rank) {
    const pid_t pid = ::fork();
    if (pid < 0) throw Error(std::string("could not start rank ") + std::to_string(rank) + ": " + std::strerror(errno));
    if (pid == 0) exec_rank(a, rank);
    g_children.push_back(pid);
  }
  ::signal(SIGINT, forward_signal);
  ::signal(SIGTERM, forward_signal);

  // Once a rank fails, the others fail on their own within the timeout (they name it); the
  // launcher gives them that long and a margin, then ends whoever is left.
  std::vector<bool> done(g_children.size(), false);
  int first_failure = 0;
  size_t running = g_children.size();
  std::chrono::steady_clock::time_point deadline{};
  while (running > 0) {
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, first_failure ? WNOHANG : 0);
    if (pid > 0) {
      for (size_t r = 0; r < g_children.size(); ++r) {
        if (g_children[r] != pid || done[r]) continue;
        done[r] = true;
        --running;
        if (exit_code_of(status) != 0) {
          std::fprintf(stderr, "pace launch: rank %zu %s\n", r, describe_status(status).c_str());
          if (!first_failure) {
            first_failure = exit_code_of(status);
            deadline = std::chrono::steady_clock::now() +
                       std::chrono::milliseconds(static_cast<int64_t>((a.timeout_s + 10.0) * 1000.0));
          }
        }
      }
      continue;
    }
    if (pid < 0 && errno != EINTR) break;
    if (first_failure && std::chrono::steady_clock::now() >= deadline) {
      for (size_t r = 0; r < g_children.size(); ++r) {
        if (done[r]) continue;
        std::fprintf(stderr, "pace launch: rank %zu did not stop within the timeout after a failure; killing it\n", r);
        ::kill(g_children[r], SIGKILL);
      }
      deadline = std::chrono::steady_clock::now() + std::chrono::hours(1);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return first_failure;
}

}  // namespace

void add_launch_command(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "launch",
      "Run one pace command as N local data-parallel processes (ranks), as torchrun does.\n"
      "Each rank gets RANK, LOCAL_RANK, WORLD_SIZE, MASTER_ADDR=127.0.0.1, MASTER_PORT and\n"
      "PACE_DIST_TIMEOUT_S; rank 0 alone writes the outputs. Exit code: the first failed rank's.\n"
      "The ranks connect over the loopback, but the rendezvous (LibTorch's TCPStore) accepts anyone\n"
      "and listens on every interface: on a machine others can reach, keep --master-port closed\n"
      "to them. Jobs across machines (torchrun, srun) set a MASTER_ADDR beyond the loopback, which\n"
      "the ranks refuse unless PACE_DIST_TRUSTED_NETWORK=1 says the network is trusted.\n"
      "Example: pace launch --nproc 2 -- policy train --data demos.h5 --objective sft --out sft.pt");
  auto a = std::make_shared<LaunchArgs>();
  cmd->add_option("--nproc", a->nproc, "number of processes (ranks)")->required();
  cmd->add_option("--master-port", a->master_port, "rendezvous port of rank 0")->capture_default_str();
  cmd->add_option("--timeout", a->timeout_s, "seconds a rank waits for a silent one before giving up")
      ->capture_default_str();
  cmd->add_option("command", a->command, "the pace command line to run (after --), e.g. policy train ...")->required();
  cmd->callback([a] {
    const int code = launch(*a);
    if (code != 0) throw CLI::RuntimeError(code);
  });
}

}  // namespace pace::cli

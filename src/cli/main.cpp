// `pace`: the command-line front end. Parsing lives here and in the *_commands.cpp files;
// the work is done by the library.
#include <signal.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <exception>
#include <functional>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "core/error.h"
#include "core/kernel_choice.h"
#include "core/log.h"
#include "data/hdf5_guard.h"
#include "nn/compute_kernels.h"

namespace {

// A fault inside libhdf5 on a file that got through its contained check (an out-of-bounds
// read that faults only with this process's heap layout, see data/hdf5_guard.h) ends in one
// line naming the file and exit 1. Any other fault keeps its default action (a core dump):
// it is a bug of ours to be found, not hidden.
void on_fatal_signal(int sig) {
  const char* file = pace::hdf5::file_being_read();
  if (file[0] != '\0') {
    const char* head = "pace: error: ";
    const char* tail = ": corrupt HDF5 file: the HDF5 library crashed reading it\n";
    (void)!::write(STDERR_FILENO, head, std::strlen(head));
    (void)!::write(STDERR_FILENO, file, std::strlen(file));
    (void)!::write(STDERR_FILENO, tail, std::strlen(tail));
    ::_exit(1);
  }
  ::signal(sig, SIG_DFL);
  ::raise(sig);
}

void install_fatal_signal_handler() {
  // Its own stack, so that a fault from exhausted stack (deep recursion) is handled too.
  static char stack[64 * 1024];
  stack_t alt{};
  alt.ss_sp = stack;
  alt.ss_size = sizeof stack;
  ::sigaltstack(&alt, nullptr);
  struct sigaction action {};
  action.sa_handler = on_fatal_signal;
  action.sa_flags = SA_ONSTACK | SA_RESETHAND;
  sigemptyset(&action.sa_mask);
  for (int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL}) ::sigaction(sig, &action, nullptr);
}

// Every verb of a group, in the order defined, after the group's summary: `pace --help`
// lists them all from the parser itself, so the list cannot fall behind the code.
void list_verbs_in_group_descriptions(CLI::App& app) {
  const auto all = std::function<bool(CLI::App*)>();
  for (CLI::App* group : app.get_subcommands(all)) {
    std::string verbs;
    for (const CLI::App* verb : group->get_subcommands(all)) verbs += (verbs.empty() ? "" : ", ") + verb->get_name();
    if (!verbs.empty()) group->description(group->get_description() + ": " + verbs);
  }
}

// CLI11 answers `pace frobnicate --help` (or `pace data frobnicate --help`) with a help page
// and exit 0. An unknown verb is an error whatever follows it: walk the words down the tree of
// verbs; where a command has verbs and takes no positional argument, the first word that is
// not an option (nor an option's value) must name one. Empty when every verb is known.
std::string unknown_verb(CLI::App& app, int argc, char** argv) {
  const auto all = std::function<bool(CLI::App*)>();
  CLI::App* at = &app;
  std::string path = "pace";
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (word == "--") break;  // what follows is another command line (pace launch)
    if (word.size() > 1 && word[0] == '-') {
      const CLI::Option* option = word.find('=') == std::string::npos ? at->get_option_no_throw(word) : nullptr;
      if (option != nullptr && option->get_expected_min() > 0) ++i;  // its value
      continue;
    }
    const std::vector<CLI::App*> verbs = at->get_subcommands(all);
    if (verbs.empty()) break;
    CLI::App* next = nullptr;
    for (CLI::App* verb : verbs) {
      if (verb->check_name(word)) next = verb;
    }
    if (next == nullptr) {
      if (!at->get_options([](const CLI::Option* o) { return o->get_positional(); }).empty()) break;
      return "unknown command '" + path + " " + word + "' (`" + path + " --help` lists the commands)";
    }
    at = next;
    path += " " + word;
  }
  return "";
}

}  // namespace

int main(int argc, char** argv) {
  if (!pace::choose_kernels(argv)) return 1;
  install_fatal_signal_handler();
  CLI::App app{
      "PACE: phase-progress-aware credit assignment for post-training robot policies.\n"
      "Example:\n"
      "  pace data inspect demos.h5\n"
      "  pace data targets demos.h5 --out targets.h5 --gamma 1.0"};
  // The kernels belong to the version: they decide the figures a seed gives (core/kernel_choice.h).
  app.set_version_flag("--version", std::function<std::string()>([] {
    return "pace 0.1.0\nkernels: " + pace::describe(pace::compute_kernels());
  }));
  app.require_subcommand(1);
  std::string log_level = "info";
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error, off")->capture_default_str();
  app.parse_complete_callback([&log_level] { pace::set_log_level(log_level); });
  pace::cli::add_data_commands(app);
  pace::cli::add_features_commands(app);
  pace::cli::add_annotate_command(app);
  pace::cli::add_sim_commands(app);
  pace::cli::add_critic_commands(app);
  pace::cli::add_credit_eval_command(app);
  pace::cli::add_credit_export_command(app);
  pace::cli::add_critic_plot_command(app);
  pace::cli::add_policy_commands(app);
  pace::cli::add_policy_eval_command(app);
  pace::cli::add_stats_commands(app);
  pace::cli::add_loop_commands(app);
  pace::cli::add_study_command(app);
  pace::cli::add_launch_command(app);
  list_verbs_in_group_descriptions(app);
  if (const std::string unknown = unknown_verb(app, argc, argv); !unknown.empty()) {
    std::fprintf(stderr, "pace: error: %s\n", unknown.c_str());
    return 1;
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // Also CLI::RuntimeError, by which `pace launch` passes on its failed rank's exit code
    // (app.exit prints nothing for it: the rank has said why).
    return app.exit(e);
  } catch (const pace::Error& e) {
    std::fprintf(stderr, "pace: error: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    // A library's message may carry a backtrace on later lines (LibTorch's do): one line.
    const std::string what = e.what();
    std::fprintf(stderr, "pace: error: %s\n", what.substr(0, what.find('\n')).c_str());
    return 1;
  } catch (...) {
    // A library's own exception type (HDF5's is not a std::exception) that no layer turned
    // into a pace::Error: still one line and exit 1, never std::terminate's abort.
    std::fprintf(stderr, "pace: error: unexpected failure inside a library (please report it)\n");
    return 1;
  }
  return 0;
}

// `pace`: the command-line front end. Parsing lives here and in the *_commands.cpp files;
// the work is done by the library.
#include <cstdio>
#include <exception>

#include "cli/commands.h"
#include "core/error.h"
#include "core/log.h"

int main(int argc, char** argv) {
  CLI::App app{
      "PACE: phase-progress-aware credit assignment for post-training robot policies.\n"
      "Example:\n"
      "  pace data inspect demos.h5\n"
      "  pace data targets demos.h5 --out targets.h5 --gamma 1.0"};
  app.set_version_flag("--version", "pace 0.1.0");
  app.require_subcommand(1);
  std::string log_level = "info";
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error, off")->capture_default_str();
  app.parse_complete_callback([&log_level] { pace::set_log_level(log_level); });
  pace::cli::add_data_commands(app);
  pace::cli::add_sim_commands(app);
  pace::cli::add_critic_commands(app);
  pace::cli::add_credit_eval_command(app);
  pace::cli::add_policy_commands(app);
  pace::cli::add_policy_eval_command(app);
  pace::cli::add_stats_commands(app);
  pace::cli::add_loop_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const pace::Error& e) {
    std::fprintf(stderr, "pace: error: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pace: error: %s\n", e.what());
    return 1;
  } catch (...) {
    // A library's own exception type (HDF5's is not a std::exception) that no layer turned
    // into a pace::Error: still one line and exit 1, never std::terminate's abort.
    std::fprintf(stderr, "pace: error: unexpected failure inside a library (please report it)\n");
    return 1;
  }
  return 0;
}

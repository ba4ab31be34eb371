// `pace loop`, `pace demo`, `pace report`: the iterative loop, the demo on configs/default.toml
// and the report. Parsing only; the work is in src/loop and src/report.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "cli/commands.h"
#include "cli/dist_group.h"
#include "core/error.h"
#include "core/progress.h"
#include "loop/loop.h"
#include "loop/loop_config.h"
#include "loop/methods.h"
#include "report/report.h"

namespace fs = std::filesystem;

namespace pace::cli {

namespace {

// configs/<name> next to the binary (build/ is inside the source tree), in the cwd, or in the
// source tree the binary was built from.
std::string find_config(const std::string& name, const char* argv0_dir) {
  std::vector<fs::path> candidates = {fs::current_path() / "configs" / name};
  if (argv0_dir && *argv0_dir) {
    candidates.push_back(fs::path(argv0_dir) / "configs" / name);
    candidates.push_back(fs::path(argv0_dir) / ".." / "configs" / name);
  }
  // CMake compiles with absolute paths, so __FILE__ (src/cli/loop_commands.cpp) names the source tree.
  const fs::path source_file(__FILE__);
  if (source_file.is_absolute())
    candidates.push_back(source_file.parent_path().parent_path().parent_path() / "configs" / name);
  for (const auto& c : candidates) {
    if (fs::exists(c)) return c.lexically_normal().string();
  }
  throw Error(
      "cannot find configs/" + name + " (looked in the working directory, next to the binary and in the source tree)",
      {"", "", "--config"});
}

std::string binary_dir() {
  std::error_code ec;
  fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : exe.parent_path().string();
}

void print_table(const std::string& run_dir) {
  report::RunResults r = report::load_run_results(run_dir);
  std::cout << report::main_table_text(r);
}

}  // namespace

void add_loop_commands(CLI::App& app) {
  {
    auto* cmd =
        app.add_subcommand("loop",
                           "The iterative loop (round 0: demos + SFT; rounds 1..N: collect, critic, credit, router,\n"
                           "distillation, evaluation) for each method, with every artefact under the run folder.\n"
                           "Example: pace loop --config configs/quick.toml --out runs/quick --methods sft,recap,pace");
    auto o = std::make_shared<loop::LoopOptions>();
    auto methods = std::make_shared<std::string>();
    auto no_report = std::make_shared<bool>(false);
    cmd->add_option("--config", o->config_path, "loop config (.toml)")->required();
    cmd->add_option("--out", o->out_dir, "run folder, e.g. runs/NAME")->required();
    std::string names;
    for (const auto& m : loop::method_specs()) names += (names.empty() ? "" : ", ") + m.name;
    cmd->add_option("--methods", *methods, "comma-separated: " + names + " (default: the config's run.methods)");
    cmd->add_flag("--resume", o->resume,
                  "continue a run folder made from the same config from its last completed step");
    cmd->add_flag("--no-report", *no_report, "do not write report.md at the end");
    cmd->callback([o, methods, no_report] {
      if (!methods->empty()) o->methods = loop::parse_method_list(*methods);
      const auto start = std::chrono::steady_clock::now();
      // Under pace launch every rank runs the loop with its share of each step (loop.h);
      // rank 0 wrote the run folder and reports it.
      o->group = join_process_group();
      loop::run_loop(*o);
      if (!speaks(o->group)) return;
      if (!*no_report) {
        std::string path = report::write_report(o->out_dir);
        std::printf("wrote %s\n", path.c_str());
      }
      print_table(o->out_dir);
      std::printf(
          "wall time %s\n",
          format_duration(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()).c_str());
    });
  }
  {
    auto* cmd =
        app.add_subcommand("demo",
                           "PACE end to end on the embedded benchmark: the loop on configs/default.toml, then the\n"
                           "main table (SFT, ReCAP, PACE) and runs/demo/report.md. --resume continues a killed demo.\n"
                           "Example: pace demo --out runs/demo");
    auto out = std::make_shared<std::string>("runs/demo");
    auto config = std::make_shared<std::string>();
    auto resume = std::make_shared<bool>(false);
    cmd->add_option("--out", *out, "run folder")->capture_default_str();
    cmd->add_option("--config", *config, "config (default: configs/default.toml of the source tree)");
    cmd->add_flag("--resume", *resume, "continue an existing demo folder (implied when it holds this config's run)");
    cmd->callback([out, config, resume] {
      loop::LoopOptions o;
      o.config_path = config->empty() ? find_config("default.toml", binary_dir().c_str()) : *config;
      o.out_dir = *out;
      // A demo folder made from the same config is continued (a finished one only reprints
      // its table); run_loop still refuses a folder made from another config.
      o.resume = *resume || fs::exists(fs::path(o.out_dir) / "config.hash");
      const auto start = std::chrono::steady_clock::now();
      o.group = join_process_group();
      loop::run_loop(o);
      if (!speaks(o.group)) return;
      std::string path = report::write_report(o.out_dir);
      std::printf("\nPACE demo (%s): main table, mean +- std over training seeds\n\n", o.config_path.c_str());
      print_table(o.out_dir);
      std::printf(
          "\nwrote %s; wall time %s\n", path.c_str(),
          format_duration(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()).c_str());
    });
  }
  {
    auto* cmd =
        app.add_subcommand("report",
                           "Rebuild RUN_DIR/report.md and its pictures from the stored artefacts of a pace loop run.\n"
                           "Example: pace report runs/demo");
    auto run = std::make_shared<std::string>();
    cmd->add_option("RUN_DIR", *run, "run folder of pace loop")->required();
    cmd->callback([run] {
      if (!fs::is_directory(*run)) throw Error("no such run folder", {*run, "", ""});
      std::string path = report::write_report(*run);
      print_table(*run);
      std::printf("wrote %s\n", path.c_str());
    });
  }
}

}  // namespace pace::cli

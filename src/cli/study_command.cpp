// `pace study`: many training seeds of one config, the final policies on development states,
// exact paired tests over the seeds. Parsing only; the work is in loop/study.h and the report
// in report/study_report.h.
#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "cli/dist_group.h"
#include "core/progress.h"
#include "loop/loop_config.h"
#include "loop/methods.h"
#include "loop/study.h"
#include "report/study_report.h"

namespace pace::cli {

void add_study_command(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "study",
      "Many training seeds of one config: the loop per seed (pretraining shared), every method's final policy\n"
      "on the development states of [study], and exact paired tests over the seeds (sign test, sign-flip,\n"
      "Holm) in RUN/study.json and RUN/report.md. Under pace launch each rank runs whole seeds.\n"
      "Example: pace study --config configs/default.toml --methods sft,filtered-bc,recap,pace --seeds 0-14 "
      "--out runs/study\n"
      "         pace launch --nproc 4 -- study --config configs/default.toml --seeds 0-99 --out runs/study100");
  auto o = std::make_shared<loop::StudyOptions>();
  auto methods = std::make_shared<std::string>();
  auto seeds = std::make_shared<std::string>();
  cmd->add_option("--config", o->config_path, "loop config (.toml) with an optional [study] section")->required();
  cmd->add_option("--out", o->out_dir, "study folder, e.g. runs/NAME")->required();
  std::string names;
  for (const auto& m : loop::method_specs()) names += (names.empty() ? "" : ", ") + m.name;
  cmd->add_option("--methods", *methods, "comma-separated: " + names + " (default: the config's run.methods)");
  cmd->add_option("--seeds", *seeds, "training seeds, e.g. 0-14 or 0,3,7 (default: the config's run.seeds)");
  cmd->add_flag("--resume", o->resume, "continue a study folder of the same config: finished seeds are kept");
  cmd->add_flag("--finished-only", o->finished_only,
                "run nothing: write study.json and report.md over the seeds finished so far (says k of n)");
  cmd->callback([o, methods, seeds] {
    if (!methods->empty()) o->methods = loop::parse_method_list(*methods);
    if (!seeds->empty()) o->seeds = loop::parse_seed_list(*seeds, "--seeds");
    const auto start = std::chrono::steady_clock::now();
    // Under pace launch the ranks split the seeds (loop/study.h); rank 0 writes the study.
    o->group = join_process_group();
    o->progress = speaks(o->group);
    const loop::StudyResult r = loop::run_study(*o);
    if (!speaks(o->group)) return;
    const std::string report_path = report::write_study_report(o->out_dir);
    std::cout << report::study_table_text(r);
    std::printf("wrote %s and %s; wall time %s\n", loop::study_json_path(o->out_dir).c_str(), report_path.c_str(),
                format_duration(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()).c_str());
  });
}

}  // namespace pace::cli

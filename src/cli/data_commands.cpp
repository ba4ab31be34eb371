// `pace data ...`: inspect, validate, import, targets.
#include <cstdio>
#include <iostream>

#include "cli/commands.h"
#include "core/error.h"
#include "core/log.h"
#include "data/dataset_summary.h"
#include "data/import.h"
#include "data/labels_store.h"
#include "data/validation.h"
#include "targets/target_labels.h"

namespace pace::cli {

namespace {

void add_inspect(CLI::App& data) {
  auto* cmd = data.add_subcommand("inspect", "Summarise an episode store: episodes, tasks, success, obs keys.\n"
                                             "Example: pace data inspect demos.h5 --json");
  auto file = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  cmd->add_option("FILE", *file, "episode store (.h5)")->required();
  cmd->add_flag("--json", *json, "print JSON instead of text");
  cmd->callback([file, json] {
    DatasetSummary summary = summarize_store(*file);
    std::cout << (*json ? summary.to_json() + "\n" : summary.to_text());
  });
}

void add_validate(CLI::App& data) {
  auto* cmd = data.add_subcommand("validate", "Check every invariant of a store; exit 0 only when it is sound.\n"
                                              "Example: pace data validate demos.h5");
  auto file = std::make_shared<std::string>();
  cmd->add_option("FILE", *file, "episode store (.h5)")->required();
  cmd->callback([file] {
    ValidationReport report = validate_store(*file);
    for (const auto& problem : report.problems) std::fprintf(stderr, "pace: invalid: %s\n", problem.c_str());
    if (!report.ok()) {
      throw Error(std::to_string(report.problems.size()) + " problem(s) found", {*file, "", ""});
    }
    std::printf("%s: ok (%lld episodes, %lld frames)\n", file->c_str(),
                static_cast<long long>(report.episodes_checked), static_cast<long long>(report.frames_checked));
  });
}

void add_import(CLI::App& data) {
  auto* cmd = data.add_subcommand("import", "Import LIBERO or robomimic HDF5 files into one PACE store.\n"
                                            "Example: pace data import KITCHEN_SCENE3_*.hdf5 --format libero "
                                            "--step-limit 520 --out libero10.h5");
  auto inputs = std::make_shared<std::vector<std::string>>();
  auto format = std::make_shared<std::string>("libero");
  auto out = std::make_shared<std::string>();
  auto step_limit = std::make_shared<int64_t>(0);
  cmd->add_option("FILE", *inputs, "input files")->required();
  cmd->add_option("--format", *format, "libero or robomimic")->capture_default_str();
  cmd->add_option("--out", *out, "output store (.h5)")->required();
  cmd->add_option("--step-limit", *step_limit, "task step limit recorded per episode (C_fail default); 0 unknown")
      ->capture_default_str();
  cmd->callback([inputs, format, out, step_limit] {
    ImportOptions options;
    options.format = parse_import_format(*format);
    if (*step_limit < 0) throw Error("must be non-negative", {"", "", "--step-limit"});
    options.step_limit = *step_limit;
    ImportResult result = import_files(*inputs, *out, options);
    std::printf("imported %lld episodes (%lld frames, %lld tasks) into %s\n", static_cast<long long>(result.episodes),
                static_cast<long long>(result.frames), static_cast<long long>(result.tasks), out->c_str());
  });
}

void add_targets(CLI::App& data) {
  auto* cmd = data.add_subcommand("targets", "Write remaining-cost targets, eq (1)-(2), for every demo to a labels file.\n"
                                             "Example: pace data targets demos.h5 --out targets.h5 --gamma 1.0");
  auto file = std::make_shared<std::string>();
  auto out = std::make_shared<std::string>();
  auto config = std::make_shared<CostConfig>();
  cmd->add_option("FILE", *file, "episode store (.h5)")->required();
  cmd->add_option("--out", *out, "labels file to write")->required();
  cmd->add_option("--gamma", config->gamma, "discount in (0,1]")->capture_default_str();
  cmd->add_option("--c-fail", config->c_fail, "failure penalty (default: the task's step limit)");
  cmd->callback([file, out, config] {
    LabelsFile labels = target_labels_for_store(*file, *config);
    write_labels(*out, labels);
    std::printf("wrote cost_target and cost_target_norm for %zu demos to %s\n", labels.episodes.size(), out->c_str());
  });
}

}  // namespace

void add_data_commands(CLI::App& app) {
  auto* data = app.add_subcommand("data", "Episode stores: inspect, validate, import, targets");
  data->require_subcommand(1);
  add_inspect(*data);
  add_validate(*data);
  add_import(*data);
  add_targets(*data);
}

}  // namespace pace::cli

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
                                             "Example: pace data inspect demos.h5 --episodes --json");
  auto file = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  auto episodes = std::make_shared<bool>(false);
  cmd->add_option("FILE", *file, "episode store (.h5)")->required();
  cmd->add_flag("--json", *json, "print JSON instead of text");
  cmd->add_flag("--episodes", *episodes,
                "list every episode: name, origin (FILE:DEMO), task, frames, outcome, source, round, frames phased");
  cmd->callback([file, json, episodes] {
    DatasetSummary summary = summarize_store(*file);
    std::cout << (*json ? summary.to_json(*episodes) + "\n" : summary.to_text(*episodes));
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
  auto* cmd = data.add_subcommand(
      "import",
      "Import LIBERO or robomimic HDF5 files into one PACE store: demonstrations, or rollouts with their outcomes.\n"
      "A rollout's outcome comes from --outcomes, else the demo's `success` attribute, else sparse 0/1 rewards;\n"
      "a rollout with none is refused. Every episode keeps its origin (FILE:DEMO).\n"
      "Example: pace data import KITCHEN_SCENE3_*.hdf5 --format libero --step-limit 520 --out libero10.h5\n"
      "Example: pace data import rollouts.hdf5 --source rollout --round 1 --outcomes outcomes.csv --append "
      "--out libero10.h5");
  auto inputs = std::make_shared<std::vector<std::string>>();
  auto format = std::make_shared<std::string>("libero");
  auto out = std::make_shared<std::string>();
  auto step_limit = std::make_shared<int64_t>(0);
  auto source = std::make_shared<std::string>("demo");
  auto round = std::make_shared<int64_t>(0);
  auto outcomes = std::make_shared<std::string>();
  auto append = std::make_shared<bool>(false);
  cmd->add_option("FILE", *inputs, "input files")->required();
  cmd->add_option("--format", *format, "libero or robomimic (checked against the file)")->capture_default_str();
  cmd->add_option("--out", *out, "output store (.h5)")->required();
  cmd->add_option("--step-limit", *step_limit, "task step limit recorded per episode (C_fail default); 0 unknown")
      ->capture_default_str();
  cmd->add_option("--source", *source, "what the episodes are: demo, rollout or correction")->capture_default_str();
  cmd->add_option("--round", *round, "post-training round that produced them")->capture_default_str();
  cmd->add_option("--outcomes", *outcomes, "outcomes file: CSV episode,success (or JSON); names DEMO or FILE:DEMO");
  cmd->add_flag("--append", *append, "add to the existing store --out instead of writing a new one");
  cmd->callback([inputs, format, out, step_limit, source, round, outcomes, append] {
    ImportOptions options;
    options.format = parse_import_format(*format);
    if (*step_limit < 0) throw Error("must be non-negative", {"", "", "--step-limit"});
    if (*round < 0) throw Error("must be non-negative", {"", "", "--round"});
    try {
      options.source = parse_source(*source);
    } catch (const Error& e) {
      throw Error(e.message(), {"", "", "--source"});
    }
    options.step_limit = *step_limit;
    options.round = *round;
    options.outcomes_path = *outcomes;
    options.append = *append;
    ImportResult result = import_files(*inputs, *out, options);
    std::printf("imported %lld %ss (%lld frames, %lld task%s; %lld successes, %lld failures) %s %s\n",
                static_cast<long long>(result.episodes), source->c_str(), static_cast<long long>(result.frames),
                static_cast<long long>(result.tasks), result.tasks == 1 ? "" : "s",
                static_cast<long long>(result.successes),
                static_cast<long long>(result.episodes - result.successes), *append ? "appended to" : "into",
                out->c_str());
    if (result.outcomes_from_file + result.outcomes_from_attr + result.outcomes_from_rewards > 0) {
      std::printf("outcomes: %lld from %s, %lld from success attributes, %lld from sparse rewards\n",
                  static_cast<long long>(result.outcomes_from_file), outcomes->empty() ? "no file" : outcomes->c_str(),
                  static_cast<long long>(result.outcomes_from_attr), static_cast<long long>(result.outcomes_from_rewards));
    }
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
  auto* data = app.add_subcommand("data", "Episode stores");
  data->require_subcommand(1);
  add_inspect(*data);
  add_validate(*data);
  add_import(*data);
  add_targets(*data);
}

}  // namespace pace::cli

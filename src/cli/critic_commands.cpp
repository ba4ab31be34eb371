// `pace critic train|eval` and `pace credit label`: the GLC-Critic and the credit labels it
// produces. Parsing only; the work is in src/critic and src/credit.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <set>

#include "cli/commands.h"
#include "cli/dist_group.h"
#include "core/config.h"
#include "core/error.h"
#include "core/log.h"
#include "credit/credit_labelling.h"
#include "credit/cross_fitting.h"
#include "credit/phase_progress_credit.h"
#include "credit/sharded_labelling.h"
#include "critic/critic.h"
#include "critic/critic_metrics.h"
#include "critic/sharded_critic_results.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "nn/torch_runtime.h"

namespace pace::cli {

namespace {

struct TrainArgs {
  std::vector<std::string> data;
  std::string out;
  std::string config_path;
  std::string variant;
  double gamma = std::nan("");
  double c_fail = std::nan("");
  int threads = 0;
  int64_t seed = -1;
  bool seed_given = false;
  int cross_fit = 0;
  std::string labelled;
};

void add_train(CLI::App& critic) {
  auto* cmd =
      critic.add_subcommand("train",
                            "Train the GLC-Critic, eq (3)-(9): stage 1 base + phase/progress, stage 2 correction.\n"
                            "Example: pace critic train --data demos.h5,rollouts.h5 --out critic.pt --variant full");
  auto args = std::make_shared<TrainArgs>();
  cmd->add_option("--data", args->data, "episode stores (.h5), comma-separated")->required()->delimiter(',');
  cmd->add_option("--out", args->out, "checkpoint to write (.pt)")->required();
  cmd->add_option("--variant", args->variant,
                  "full, raw, no-temporal, no-motion, no-phase, no-progress (default full)");
  cmd->add_option("--gamma", args->gamma, "discount in (0,1] (default 1.0)");
  cmd->add_option("--c-fail", args->c_fail, "failure penalty (default: the task's step limit)");
  cmd->add_option("--config", args->config_path, "TOML file whose [critic] section overlays the defaults");
  cmd->add_option("--threads", args->threads,
                  "threads (default 1): training runs in-process shards of every batch, labelling passes at once");
  cmd->add_option("--seed", args->seed, "seed for initialisation, split and batch order (default 0)");
  cmd->add_option("--cross-fit", args->cross_fit,
                  "K >= 2: also train K critics, critic f without fold f of the --labelled store's episodes,\n"
                  "as OUT-stem.fold<f>.pt and OUT-stem.folds.json for `pace credit label|eval --cross-fit`");
  cmd->add_option("--labelled", args->labelled, "with --cross-fit: the store the labels will be for");
  cmd->callback([args] {
    CriticConfig config;
    if (!args->config_path.empty()) {
      ConfigDocument doc = ConfigDocument::from_file(args->config_path);
      ConfigSection section = doc.section("critic");
      config.overlay(section);  // other sections belong to other commands
    }
    if (!args->variant.empty()) config.variant = parse_variant(args->variant);
    if (!std::isnan(args->gamma)) config.cost.gamma = args->gamma;
    if (!std::isnan(args->c_fail)) {
      if (!(args->c_fail >= 0.0)) throw Error("must be non-negative", {"", "", "--c-fail"});
      config.cost.c_fail = args->c_fail;
    }
    if (args->threads != 0) {
      if (args->threads < 0) throw Error("must be positive", {"", "", "--threads"});
      config.threads = args->threads;
    }
    if (args->seed >= 0) config.seed = args->seed;
    config.validate();
    if (args->cross_fit == 1 || args->cross_fit < 0) throw Error("must be 0 (off) or at least 2", {"", "", "--cross-fit"});
    if ((args->cross_fit >= 2) != !args->labelled.empty()) {
      throw Error("--cross-fit and --labelled go together", {"", "", args->labelled.empty() ? "--labelled" : "--cross-fit"});
    }
    if (!args->labelled.empty()) EpisodeReader check(args->labelled);  // a bad store before any training
    const auto group = join_process_group();
    Critic critic = Critic::train_files(args->data, config, /*progress_bar=*/speaks(group), group.get());
    const std::string stem = (std::filesystem::path(args->out).parent_path() /
                              std::filesystem::path(args->out).stem()).string();
    CrossFit fit;
    if (args->cross_fit >= 2) {
      fit = train_cross_fitted(args->data, args->labelled, config, args->cross_fit, stem, speaks(group), group.get());
    }
    if (!speaks(group)) return;  // every rank holds the same weights; rank 0 writes them
    critic.save(args->out);
    if (args->cross_fit >= 2) {
      fit.write(stem + ".folds.json");
      std::printf("wrote %s.folds.json (%d fold critics for the %zu episodes of %s)\n", stem.c_str(), fit.folds,
                  fit.fold_of.size(), args->labelled.c_str());
    }
    double best_mae = std::nan("");
    for (const auto& e : critic.training_log()) {
      if (e.improved) best_mae = e.valid_mae;  // the restored weights are the last improvement
    }
    std::printf("wrote %s (%s critic, %zu tasks, %zu validation episodes, final validation MAE %.3f in return units)\n",
                args->out.c_str(), variant_name(config.variant).c_str(), critic.tasks().size(),
                critic.validation_episodes().size(), best_mae);
    if (group) {
      std::printf("data-parallel over %d ranks: %.3f s in the gradient all-reduce over %lld steps\n",
                  group->world_size(), critic.all_reduce_s(), static_cast<long long>(critic.all_reduce_steps()));
    }
  });
}

// Episodes of the store the metrics are computed over.
std::vector<std::string> eval_episode_names(const EpisodeReader& reader, const std::string& split) {
  std::vector<std::string> names;
  auto valid = reader.dataset_info().masks.find("valid");
  const bool has_valid = valid != reader.dataset_info().masks.end() && !valid->second.empty();
  if (split == "valid" && !has_valid) throw Error("the store has no mask/valid", {reader.path(), "", "mask/valid"});
  if (split == "valid" || (split == "auto" && has_valid)) return valid->second;
  if (split != "all" && split != "auto")
    throw Error("split must be auto, all or valid, got '" + split + "'", {"", "", "--split"});
  for (const auto& info : reader.episodes()) names.push_back(info.name);
  return names;
}

void add_eval(CLI::App& critic) {
  auto* cmd =
      critic.add_subcommand("eval",
                            "Critic metrics in return units: held-out MAE, boundary MAE (+-10 steps of a phase\n"
                            "transition), boundary Spearman; overall and per task, for C_hat and C_raw.\n"
                            "Example: pace critic eval --critic critic.pt --data valid.h5 --json");
  auto critic_path = std::make_shared<std::string>();
  auto data = std::make_shared<std::vector<std::string>>();
  auto json = std::make_shared<bool>(false);
  auto split = std::make_shared<std::string>("auto");
  auto threads = std::make_shared<int>(1);
  cmd->add_option("--critic", *critic_path, "critic checkpoint (.pt)")->required();
  cmd->add_option("--data", *data, "episode stores (.h5), comma-separated: metrics pool their frames")
      ->required()
      ->delimiter(',');
  cmd->add_option("--split", *split, "auto (mask/valid when the store has one, else all), all, valid")
      ->capture_default_str();
  cmd->add_option("--threads", *threads, "LibTorch intra-op threads")->capture_default_str();
  cmd->add_flag("--json", *json, "print JSON instead of text");
  cmd->callback([critic_path, data, json, split, threads] {
    set_torch_threads(*threads);
    Critic critic = Critic::load(*critic_path);
    std::vector<StoredEpisode> episodes;
    for (const auto& path : *data) {
      EpisodeReader reader(path);
      critic.check_compatible(reader);
      for (const auto& name : eval_episode_names(reader, *split)) episodes.push_back({path, name});
    }
    // Under pace launch each rank evaluates its block of the episodes; rank 0 prints.
    const auto group = join_process_group();
    const std::vector<CriticEpisodeResult> results = critic_stored_results(group.get(), critic, episodes);
    if (!speaks(group)) return;
    CriticMetrics metrics = compute_critic_metrics(results, 10);
    std::cout << (*json ? metrics.to_json() + "\n" : metrics.to_text());
  });
}

void add_label(CLI::App& credit) {
  auto* cmd = credit.add_subcommand(
      "label",
      "Per-frame costs, credit (eq 10) and conditions (0 none, 1 positive, 2 negative) with\n"
      "task-wise thresholds and positive-sample protection. gamma and C_fail come from the critic.\n"
      "Example: pace credit label --critic critic.pt --data rollouts.h5 --out labels.h5 --config configs/quick.toml");
  struct Args {
    std::string critic, data, out, config_path;
    CreditConfig flags;  // the values of the flags given (defaults for the help text)
    std::string source;  // empty: the config's [credit] source
    std::string failure_end;  // empty: the config's [credit] failure_end
    std::string cross_fit;    // a cross-fit's JSON: each episode labelled by its fold's critic
    int threads = 1;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--critic", a->critic, "critic checkpoint (.pt); required unless --cross-fit");
  cmd->add_option("--data", a->data, "episode store (.h5)")->required();
  cmd->add_option("--out", a->out, "labels file to write (.h5)")->required();
  cmd->add_option("--config", a->config_path, "TOML file whose [credit] section overlays the defaults");
  auto* horizon = cmd->add_option("--horizon", a->flags.horizon, "H of eq (10)")->capture_default_str();
  auto* q_pos = cmd->add_option("--q-pos", a->flags.q_pos, "top fraction of a task's frames that is positive")
                    ->capture_default_str();
  auto* q_neg = cmd->add_option("--q-neg", a->flags.q_neg, "bottom fraction that is negative")->capture_default_str();
  auto* rho_fail = cmd->add_option("--rho-fail", a->flags.rho_fail,
                                   "cap on failed-episode positives as a fraction of a task's positives")
                       ->capture_default_str();
  cmd->add_option("--source", a->source,
                  "what eq (10) is computed on: cost (C_hat, the paper), phase_progress (the critic's phase\n"
                  "and progress heads), or privileged_progress (the simulator's, a diagnostic upper bound)\n"
                  "(default: [credit] source of --config, else cost; credit/phase_progress_credit.h)")
      ->check(CLI::IsMember({"cost", "phase_progress", "privileged_progress"}));
  auto* failure_end = cmd->add_option("--failure-end", a->failure_end,
                                      "how eq (10) ends on a failure's last H frames: terminal (the paper), "
                                      "truncated (bootstrap from the last frame's cost) or excluded (no condition)\n"
                                      "(default: [credit] failure_end of --config, else " +
                                          failure_end_name(CreditConfig{}.failure_end) + ")")
                           ->check(CLI::IsMember({"terminal", "truncated", "excluded"}));
  cmd->add_option("--cross-fit", a->cross_fit,
                  "a cross-fit (`pace critic train --cross-fit`): each episode labelled by the fold critic\n"
                  "that did not train on it (--critic is not read then)");
  cmd->add_option("--threads", a->threads, "LibTorch intra-op threads")->capture_default_str();
  cmd->callback([a, horizon, q_pos, q_neg, rho_fail, failure_end] {
    CreditConfig config;
    if (!a->config_path.empty()) {
      ConfigDocument doc = ConfigDocument::from_file(a->config_path);
      ConfigSection section = doc.section("credit");
      config.overlay(section);  // other sections belong to other commands
    }
    // Flags given on the command line win over the file.
    if (horizon->count()) config.horizon = a->flags.horizon;
    if (q_pos->count()) config.q_pos = a->flags.q_pos;
    if (q_neg->count()) config.q_neg = a->flags.q_neg;
    if (rho_fail->count()) config.rho_fail = a->flags.rho_fail;
    if (failure_end->count()) config.failure_end = parse_failure_end(a->failure_end);
    const bool privileged = a->source == "privileged_progress";
    if (!a->source.empty() && !privileged) config.source = parse_credit_source(a->source);
    validate_credit_config(config);
    set_torch_threads(a->threads);
    // Under pace launch each rank labels its block of episodes; rank 0 writes the whole file.
    const auto group = join_process_group();
    if (!a->cross_fit.empty()) {
      if (privileged) throw Error("privileged credit does not come from a critic", {"", "", "--cross-fit"});
      if (!speaks(group)) return;  // one process labels a cross-fit
    }
    CreditLabelling result;
    if (!a->cross_fit.empty()) {
      result = label_cross_fitted(CrossFit::read(a->cross_fit), a->cross_fit, a->data, config);
    } else {
      if (a->critic.empty()) throw Error("--critic or --cross-fit is required", {"", "", "--critic"});
      const Critic critic = Critic::load(a->critic);
      result = label_episodes_sharded(group.get(), critic, a->critic, a->data, config);
      if (!speaks(group)) return;
      if (privileged) use_privileged_progress_credit(result, a->data, config, critic.cost_model());
    }
    write_labels(a->out, result.labels);
    int64_t positives = 0, negatives = 0, frames = 0, tail = 0, tail_positives = 0;
    for (const auto& [task, t] : result.conditions.thresholds) {
      positives += t.positives;
      negatives += t.negatives;
      tail += t.failed_tail_frames;
      tail_positives += t.failed_tail_positives;
    }
    for (const auto& [name, l] : result.labels.episodes) frames += static_cast<int64_t>(l.ints.at("condition").size());
    std::printf(
        "wrote %s: %zu demos, %lld frames, %lld positive, %lld negative (credit from %s, H %d, q_pos %g, q_neg %g, "
        "rho_fail %g, failure end %s); failures' last H frames: %lld of %lld positive\n",
        a->out.c_str(), result.labels.episodes.size(), static_cast<long long>(frames),
        static_cast<long long>(positives), static_cast<long long>(negatives),
        result.labels.string_attrs.at("credit_source").c_str(), config.horizon, config.q_pos,
        config.q_neg, config.rho_fail, failure_end_name(config.failure_end).c_str(), static_cast<long long>(tail_positives),
        static_cast<long long>(tail));
  });
}

}  // namespace

void add_critic_commands(CLI::App& app) {
  auto* critic = app.add_subcommand("critic", "GLC-Critic");
  critic->require_subcommand(1);
  add_train(*critic);
  add_eval(*critic);
  auto* credit = app.add_subcommand("credit", "Step-level credit");
  credit->require_subcommand(1);
  add_label(*credit);
}

}  // namespace pace::cli

// `pace credit eval`: the critic's credit against Monte-Carlo values from restored frames.
// Parsing and printing only; the work is eval::evaluate_credit_files.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "eval/credit_eval.h"
#include "nn/visual_features.h"

namespace pace::cli {

void add_credit_eval_command(CLI::App& app) {
  CLI::App* credit = app.get_subcommand("credit");
  auto* cmd = credit->add_subcommand(
      "eval",
      "Check step-level credit against Monte-Carlo ground truth: at K frames of every episode the simulator is\n"
      "restored exactly (reset to the episode's init state, replay its actions), the policy is rolled out N\n"
      "times to success or the step limit, and the mean remaining cost (eq 2, the critic's gamma and C_fail)\n"
      "is the value V. Reports per task and overall: MAE of C_hat and C_raw against V and against the realised\n"
      "return y, MAE of y against V (outcome noise), Spearman between the critic's eq (10) credit and V's, and\n"
      "the precision of the positive / negative labels against labels from V's credit.\n"
      "Example: pace credit eval --critic critic.pt --policy policy.pt --data rollouts.h5 --frames-per-episode 4 "
      "--rollouts 8 --json");
  struct Args {
    std::string critic, policy, data, labels, out, cross_fit, encoder;
    std::string source = "cost";
    std::string anchors = "phase";
    std::string leaderboard_out;
    std::string failure_end = failure_end_name(CreditConfig{}.failure_end);
    eval::CreditEvalOptions options;
    bool json = false;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--critic", a->critic, "critic checkpoint (.pt) from `pace critic train`")->required();
  cmd->add_option("--policy", a->policy, "policy checkpoint (.pt) rolled out from the restored frames")->required();
  cmd->add_option("--data", a->data, "episode store (.h5) collected in the benchmark (`pace sim collect`)")->required();
  cmd->add_option(
      "--labels", a->labels,
      "labels file (`pace credit label`) whose conditions are checked; default: recomputed from the critic");
  cmd->add_option("--cross-fit", a->cross_fit,
                  "a cross-fit (`pace critic train --cross-fit`, or a loop round's critic.folds.json): each\n"
                  "episode's credit from the fold critic that did not train on it; --critic gives the cost model");
  cmd->add_option("--encoder", a->encoder,
                  "the frozen visual encoder (`pace encoder train`, a loop's RUN/shared/pretrain/visual_encoder.pt) whose\n"
                  "obs/features the critic reads: computed from the store's camera first, as `pace data\n"
                  "features` does, for a store that has frames but no features");
  cmd->add_option("--frames-per-episode", a->options.frames_per_episode,
                  "K anchor frames per episode, phase boundaries first; 0 = two per phase")
      ->capture_default_str();
  cmd->add_option("--anchors", a->anchors,
                  "phase (phase boundaries first, then evenly spaced) or stratified (one frame drawn in each of K\n"
                  "equal strata of an episode)")
      ->check(CLI::IsMember({"phase", "stratified"}))
      ->capture_default_str();
  cmd->add_option("--rollouts", a->options.rollouts,
                  "N continuations per frame, >= 2 (the two halves give the ground truth's reliability)")
      ->capture_default_str();
  cmd->add_option("--bootstrap", a->options.bootstrap,
                  "resamples of episodes for the correlations' 95% intervals, 0 = none")
      ->capture_default_str();
  cmd->add_flag("--leaderboard", a->options.leaderboard,
                "also rank every credit source (C_hat with each failure end, C_raw, the phase-progress heads, the\n"
                "simulator's privileged progress, outcome only, random) against the same Monte-Carlo credit");
  cmd->add_option("--leaderboard-out", a->leaderboard_out, "write the leaderboard as a markdown table here, atomically");
  cmd->add_flag("--shared-noise", a->options.shared_noise,
                "common random numbers: continuation n of every frame of an episode shares its seed, and the\n"
                "policy draws noise per row by episode step, so the rollouts from t and t + H share it");
  cmd->add_option("--failure-end", a->failure_end,
                  "how the critic's eq (10) ends on a failure's last H frames: terminal (the paper), truncated or\n"
                  "excluded (with --labels: the labels' own)")
      ->check(CLI::IsMember({"terminal", "truncated", "excluded"}))
      ->capture_default_str();
  cmd->add_option("--seed", a->options.seed, "seed of the continuations")->capture_default_str();
  cmd->add_option("--threads", a->options.num_threads,
                  "simulation threads, 0 = all cores (results do not depend on it)")
      ->capture_default_str();
  cmd->add_option("--envs", a->options.num_envs, "environments per task (part of the result: batches depend on it)")
      ->capture_default_str();
  cmd->add_option("--horizon", a->options.credit.horizon, "H of eq (10) (with --labels: the labels' own)")
      ->capture_default_str();
  cmd->add_option("--q-pos", a->options.credit.q_pos, "top fraction of a task's frames that is positive")
      ->capture_default_str();
  cmd->add_option("--q-neg", a->options.credit.q_neg, "bottom fraction that is negative")->capture_default_str();
  cmd->add_option("--source", a->source,
                  "what the critic's credit is computed on: cost (C_hat, eq (10)) or phase_progress (its phase and\n"
                  "progress heads; credit/phase_progress_credit.h) (with --labels: the labels' own)")
      ->check(CLI::IsMember({"cost", "phase_progress"}))
      ->capture_default_str();
  cmd->add_option("--out", a->out, "also write the JSON result to this file, atomically");
  cmd->add_flag("--json", a->json, "print JSON (per-frame values included) instead of text");
  cmd->callback([a] {
    a->options.credit.source = parse_credit_source(a->source);
    a->options.credit.failure_end = parse_failure_end(a->failure_end);
    a->options.anchors = eval::parse_anchor_choice(a->anchors);
    if (!a->leaderboard_out.empty()) a->options.leaderboard = true;
    // --encoder: the store with the encoder's obs/features, in a temporary file removed after.
    struct RemovedAfter {
      std::string path;
      ~RemovedAfter() {
        if (!path.empty()) std::filesystem::remove(path);
      }
    } featured;
    std::string data = a->data;
    if (!a->encoder.empty()) {
      featured.path = (std::filesystem::temp_directory_path() /
                       ("pace-credit-eval-features-" + std::to_string(::getpid()) + ".h5"))
                          .string();
      nn::add_visual_features(nn::VisualFeatureEncoder::load(a->encoder), a->data, featured.path,
                              /*keep_images=*/false);
      data = featured.path;
    }
    eval::CreditEvalPaths paths{a->critic, a->policy, data, a->labels, a->cross_fit};
    eval::CreditEvalResult result;
    try {
      result = eval::evaluate_credit_files(paths, a->options, /*progress_bar=*/true);
    } catch (const Error& e) {
      // The temporary store is the user's store with features: errors name the user's.
      if (featured.path.empty() || e.context().file != featured.path) throw;
      throw Error(e.message(), {a->data, e.context().episode, e.context().key});
    }
    nlohmann::json j = nlohmann::json::parse(result.to_json());
    j["critic"] = a->critic;
    j["policy"] = a->policy;
    j["data"] = a->data;
    if (!a->out.empty()) write_text_file_atomically(a->out, j.dump() + "\n");
    if (!a->leaderboard_out.empty()) write_text_file_atomically(a->leaderboard_out, result.leaderboard_markdown());
    if (a->json) {
      std::cout << j.dump() << "\n";
    } else {
      std::printf("%s on %s, critic %s:\n", a->policy.c_str(), a->data.c_str(), a->critic.c_str());
      std::cout << result.to_text();
      if (!result.leaderboard.empty()) std::cout << "\n" << result.leaderboard_markdown();
      if (!a->out.empty()) std::printf("result written to %s\n", a->out.c_str());
    }
  });
}

}  // namespace pace::cli

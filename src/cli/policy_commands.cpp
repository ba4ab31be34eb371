// `pace policy ...`: train a flow-matching action policy (SFT, PR-CFG, FACD, ReCAP) and
// route the next round's objective. Evaluation in the benchmark (`pace policy eval`) comes
// with the simulator's policy hook.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "cli/commands.h"
#include "cli/dist_group.h"
#include "core/config.h"
#include "core/error.h"
#include "core/log.h"
#include "data/episode_store.h"
#include "loop/loop_config.h"
#include "loop/pretrain.h"
#include "policy/policy.h"
#include "policy/router.h"

namespace pace::cli {

namespace {

struct TrainArgs {
  std::string data, labels, objective, init, out, config;
  std::vector<std::string> obs_keys;
  int64_t seed = -1;
  int steps = 0;
  bool freeze_encoder = false;
  bool json = false;
};

// The keys of the loop's policy ([observations] policy) that the store's first episode has:
// what a policy trained by hand reads unless told otherwise, so that `pace policy eval` on the
// benchmark can run it. None of them: a pace::Error naming the store and --obs-keys.
std::vector<std::string> loop_policy_keys_in(const std::string& data) {
  const EpisodeReader reader(data);
  if (reader.episodes().empty()) return {};  // the trainer says what is wrong with an empty store
  std::set<std::string> have;
  for (const ObsKeyInfo& k : reader.obs_keys(reader.episodes().front().name)) have.insert(k.key);
  std::vector<std::string> keys;
  for (const std::string& k : loop::ObservationSettings{}.policy) {
    if (have.count(k)) keys.push_back(k);
  }
  if (keys.empty()) {
    throw Error("the store has none of the loop policy's observations (obs/state, obs/proprio): name the keys",
                {data, "", "--obs-keys"});
  }
  return keys;
}

void add_train(CLI::App& policy) {
  auto* cmd = policy.add_subcommand("train",
                                    "Train a flow-matching action-chunk policy on a store (eq (11)-(16)).\n"
                                    "Example: pace policy train --data round1.h5 --labels labels.h5 --objective prcfg "
                                    "--init sft.pt --out policy.pt --config configs/quick.toml");
  auto a = std::make_shared<TrainArgs>();
  cmd->add_option("--data", a->data, "episode store (.h5)")->required();
  cmd->add_option("--labels", a->labels, "labels file with a `condition` column (pace credit label)");
  cmd->add_option("--objective", a->objective, "sft, prcfg, facd or recap")->required();
  cmd->add_option("--init", a->init, "continue from this policy checkpoint");
  cmd->add_option("--out", a->out, "output checkpoint (.pt)")->required();
  cmd->add_option("--config", a->config, "TOML file; its [policy] table overlays the defaults");
  cmd->add_option("--obs-keys", a->obs_keys,
                  "observation keys the policy reads, comma-separated (default: [policy] obs_keys of --config,\n"
                  "else the --init checkpoint's, else those of the loop's policy the store has: state, proprio;\n"
                  "a loop's train.h5 also carries the critic's features, which `pace policy eval` cannot give)")
      ->delimiter(',');
  cmd->add_option("--seed", a->seed, "overrides policy.seed");
  cmd->add_option("--steps", a->steps, "overrides policy.steps");
  cmd->add_flag("--freeze-encoder", a->freeze_encoder, "keep the observation encoder fixed (paper: frozen backbone)");
  cmd->add_flag("--json", a->json, "print the training summary as JSON");
  cmd->callback([a] {
    PolicyTrainRequest request;
    request.data_path = a->data;
    request.labels_path = a->labels;
    request.init_path = a->init;
    if (!a->config.empty()) {
      ConfigDocument doc = ConfigDocument::from_file(a->config);
      ConfigSection section = doc.section("policy");
      request.config.overlay(section);
    }
    if (!a->obs_keys.empty()) {
      request.config.encoder.obs_keys = a->obs_keys;
    } else if (request.config.encoder.obs_keys.empty() && a->init.empty()) {
      request.config.encoder.obs_keys = loop_policy_keys_in(a->data);
    }
    request.config.objective = parse_objective(a->objective);
    if (a->seed >= 0) request.config.seed = a->seed;
    if (a->steps < 0) throw Error("--steps must be positive", {"", "", "--steps"});
    if (a->steps > 0) request.config.steps = a->steps;
    if (a->freeze_encoder) request.config.freeze_encoder = true;
    request.group = join_process_group();
    request.progress_bar = speaks(request.group);
    PolicyTrainSummary summary;
    Policy policy = Policy::train_files(request, &summary);
    if (!speaks(request.group)) return;  // every rank holds the same weights; rank 0 writes them
    policy.save(a->out);
    const PolicyTrainLog last = summary.log.empty() ? PolicyTrainLog{} : summary.log.back();
    if (a->json) {
      nlohmann::json j;
      j["out"] = a->out;
      j["objective"] = objective_name(policy.config().objective);
      j["trained_branches"] = policy.trained().to_string();
      j["objective_history"] = policy.objective_history();
      j["episodes"] = summary.episodes;
      j["frames"] = summary.frames;
      j["positive_frames"] = summary.positive_frames;
      j["negative_frames"] = summary.negative_frames;
      if (!summary.fallback.empty()) j["fallback"] = summary.fallback;
      j["steps"] = last.step;
      j["final_loss"] = last.loss;
      j["ranks"] = request.group ? request.group->world_size() : 1;
      j["train_s"] = summary.train_s;
      j["all_reduce_s"] = summary.all_reduce_s;
      std::cout << j.dump() << "\n";
    } else {
      std::printf(
          "%s: %s policy, %lld episodes, %lld frames (%lld positive, %lld negative), %d steps, loss %.4f, "
          "branches {%s}\n",
          a->out.c_str(), objective_name(policy.config().objective).c_str(), static_cast<long long>(summary.episodes),
          static_cast<long long>(summary.frames), static_cast<long long>(summary.positive_frames),
          static_cast<long long>(summary.negative_frames), last.step, last.loss, policy.trained().to_string().c_str());
      if (!summary.fallback.empty()) std::printf("objective fell back: %s\n", summary.fallback.c_str());
    }
  });
}

struct PretrainArgs {
  std::string config = "configs/default.toml", out, corpus;
  int steps = 0;
  bool json = false;
};

// The loop's pretraining stage on its own: the corpus from [pretrain], the policy's
// architecture from [policy] of the same config (so the checkpoint fits the loop's SFT).
void add_pretrain(CLI::App& policy) {
  auto* cmd = policy.add_subcommand(
      "pretrain",
      "Pretrain the multi-task base policy (the stand-in for a pretrained VLA) on a generated corpus.\n"
      "Example: pace policy pretrain --config configs/default.toml --out pretrained.pt --corpus corpus.h5\n"
      "then:    pace policy train --data demos.h5 --objective sft --init pretrained.pt --out sft.pt");
  auto a = std::make_shared<PretrainArgs>();
  cmd->add_option("--config", a->config, "loop config: its [pretrain] and [policy] tables")->capture_default_str();
  cmd->add_option("--out", a->out, "output checkpoint (.pt), written atomically")->required();
  cmd->add_option("--corpus", a->corpus, "keep the corpus in this store (.h5); reused if it exists");
  cmd->add_option("--steps", a->steps, "overrides pretrain.steps");
  cmd->add_flag("--json", a->json, "print the summary as JSON");
  cmd->callback([a] {
    loop::LoopConfig config = loop::LoopConfig::from_file(a->config);
    if (a->steps < 0) throw Error("--steps must be positive", {"", "", "--steps"});
    if (a->steps > 0) config.pretrain.steps = a->steps;
    config.pretrain.enabled = true;  // asked for explicitly; pretrain_policy re-validates the config
    if (std::filesystem::exists(a->out)) throw Error("the output exists; choose another --out", {a->out, "", "--out"});
    // Without --corpus the corpus lives beside the output under a temporary name, removed
    // after; one left by a killed run may come from another config, so it is never reused.
    const bool keep = !a->corpus.empty();
    const std::string corpus = keep ? a->corpus : a->out + ".corpus.tmp.h5";
    if (!keep) std::filesystem::remove(corpus);
    loop::PretrainResult r;
    try {
      r = loop::pretrain_policy(config, {corpus, a->out, ""}, true);
    } catch (...) {
      if (!keep) std::filesystem::remove(corpus);
      throw;
    }
    if (!keep) std::filesystem::remove(corpus);
    if (a->json) {
      std::cout << r.to_json() << "\n";
    } else {
      std::printf(
          "%s: pretrained on %lld episodes (%lld successful), %lld frames, %d steps, loss %.4f (%.0f s + %.0f s)\n",
          a->out.c_str(), static_cast<long long>(r.episodes), static_cast<long long>(r.successes),
          static_cast<long long>(r.frames), config.pretrain.steps, r.final_loss, r.collect_s, r.train_s);
    }
  });
}

void add_route(CLI::App& policy) {
  auto* cmd =
      policy.add_subcommand("route",
                            "Choose the next round's objective from the incoming policy's success rate (PPD router).\n"
                            "Example: pace policy route --success 0.42 --boundary 0.5 --json");
  auto success = std::make_shared<double>(0.0);
  auto boundary = std::make_shared<double>(0.5);
  auto round = std::make_shared<int64_t>(0);
  auto json = std::make_shared<bool>(false);
  cmd->add_option("--success", *success, "average rollout success rate over tasks, in [0, 1]")->required();
  cmd->add_option("--boundary", *boundary, "prcfg at or below, facd above")->capture_default_str();
  cmd->add_option("--round", *round, "round number recorded with the decision")->capture_default_str();
  cmd->add_flag("--json", *json, "print the decision record as JSON");
  cmd->callback([success, boundary, round, json] {
    RouterConfig config;
    config.boundary = *boundary;
    RouterDecision d = route_objective(*success, config, *round);
    std::cout << (*json ? d.to_json() : objective_name(d.choice) + " (" + d.reason + ")") << "\n";
  });
}

}  // namespace

void add_policy_commands(CLI::App& app) {
  auto* policy = app.add_subcommand("policy", "Action policy (SFT, PR-CFG, FACD, ReCAP)");
  policy->require_subcommand(1);
  add_train(*policy);
  add_pretrain(*policy);
  add_route(*policy);
}

}  // namespace pace::cli

// `pace policy eval`: rollouts of a trained policy in the embedded benchmark on a fixed
// ordered set of evaluation initial states; SR per task and overall, AvgT over successes.
#include <cstdio>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/commands.h"
#include "cli/dist_group.h"
#include "cli/encoder_flag.h"
#include "cli/guidance_flags.h"
#include "cli/video_flags.h"
#include "core/error.h"
#include "core/progress.h"
#include "eval/policy_action_source.h"
#include "eval/rollout_evaluation.h"
#include "eval/rollout_videos.h"
#include "eval/sharded_rollouts.h"
#include "policy/policy.h"
#include "sim/tasks/tasks.h"

namespace pace::cli {

void add_policy_eval_command(CLI::App& app) {
  CLI::App* policy = app.get_subcommand("policy");
  auto* cmd = policy->add_subcommand(
      "eval",
      "Evaluate a policy by rollouts in the benchmark: SR per task and overall, AvgT over successes.\n"
      "Trial i of a task starts from init state first + i (default 1000, disjoint from training's "
      "0..999), so two policies evaluated alike are paired trial by trial.\n"
      "Example: pace policy eval --policy policy.pt --tasks all --trials 20 --seed 1 --guidance prcfg "
      "--eta 1.5 --json\n"
      "Example: pace policy eval --policy policy.pt --tasks 0,3 --trials 10 --video videos --video-which "
      "outcomes --critic critic.pt");
  struct Args {
    std::string policy, tasks = "all", obs = "auto", record, encoder;
    int64_t trials = 50, first_init_state = 1000;
    uint64_t seed = 0;
    size_t threads = 0, envs = 0;
    int image_size = 0;
    bool json = false;
  };
  auto a = std::make_shared<Args>();
  auto video = std::make_shared<VideoFlags>();
  auto guidance = std::make_shared<GuidanceFlags>();
  cmd->add_option("--policy", a->policy, "policy checkpoint (.pt) from `pace policy train`")->required();
  cmd->add_option("--tasks", a->tasks, "all, or comma-separated task ids / names")->capture_default_str();
  cmd->add_option("--trials", a->trials, "trials (evaluation initial states) per task")->capture_default_str();
  cmd->add_option("--seed", a->seed, "seed of the episodes' sampling noise")->capture_default_str();
  cmd->add_option("--first-init-state", a->first_init_state, "init state of each task's first trial")
      ->capture_default_str();
  add_guidance_flags(cmd, *guidance);
  cmd->add_option("--obs", a->obs, "auto (what the policy reads), state, rgb or state+rgb")->capture_default_str();
  cmd->add_option("--image-size", a->image_size, "square image size for rgb, 0 = the policy's")->capture_default_str();
  cmd->add_option("--threads", a->threads, "simulation threads, 0 = all cores (results do not depend on it)")
      ->capture_default_str();
  cmd->add_option("--envs", a->envs, "environments per task, 0 = min(trials, 8)")->capture_default_str();
  cmd->add_option("--record", a->record, "also write the rollouts to this store (.h5), atomically");
  cmd->add_flag("--json", a->json, "print the result as JSON (per-trial success and lengths included)");
  add_video_flags(cmd, *video);
  add_encoder_flag(cmd, a->encoder);
  cmd->callback([a, video, guidance] {
    if (a->trials <= 0) throw Error("--trials must be positive", {"", "", "--trials"});
    if (a->first_init_state < 0) throw Error("--first-init-state must be >= 0", {"", "", "--first-init-state"});
    eval::RolloutEvalOptions options;
    options.task_ids = sim::parse_task_list(a->tasks);  // before loading: a bad list fails fast
    // Video flags are checked (and the critic loaded) before anything runs; without --video
    // there is no filmer and no video work at all.
    std::unique_ptr<sim::RolloutFilmer> filmer;
    if (sim::VideoSettings vs = video_settings(*video); !vs.dir.empty()) {
      filmer = std::make_unique<sim::RolloutFilmer>(std::move(vs));
    }
    auto policy = std::make_shared<const Policy>(Policy::load(a->policy));
    // The guidance of the policy's objective (as the loop evaluates it) unless the flags say otherwise.
    const GuidanceRule rule = guidance->rule(policy->config().objective, policy->config().guidance, a->policy);
    options.trials_per_task = a->trials;
    options.first_init_state = a->first_init_state;
    options.seed = a->seed;
    options.num_threads = a->threads;
    options.num_envs = a->envs;
    // Checked before any environment is built: one clear line, nothing written.
    eval::PolicyRollouts rollouts = eval::policy_rollouts(policy, rule, a->policy, a->obs, a->image_size,
                                                          encoder_from_flag(a->encoder));
    options.env = rollouts.env;
    sim::ActionSourceFactory factory = std::move(rollouts.factory);
    const auto group = join_process_group();
    ProgressBar bar("eval", static_cast<int64_t>(options.task_ids.size()) * a->trials, speaks(group));
    eval::EvalResult result = eval::evaluate_rollouts_sharded(group.get(), options, factory, &bar, a->record,
                                                              filmer.get());
    bar.finish();
    if (!speaks(group)) return;
    const std::vector<sim::RolloutVideo> videos = filmer ? filmer->write() : std::vector<sim::RolloutVideo>{};
    result.objective = objective_name(policy->config().objective);
    result.guidance = guidance_name(rule.kind);
    if (a->json) {
      nlohmann::json j = nlohmann::json::parse(result.to_json());
      j["policy"] = a->policy;
      j["eta"] = rule.eta;
      j["eta_plus"] = rule.eta_plus;
      j["eta_minus"] = rule.eta_minus;
      if (!a->record.empty()) j["record"] = a->record;
      if (filmer) j["videos"] = nlohmann::json::parse(videos_json(videos));
      std::cout << j.dump() << "\n";
    } else {
      std::printf("%s (%s policy, guidance %s): %lld trials per task from init state %lld, seed %llu\n",
                  a->policy.c_str(), objective_name(policy->config().objective).c_str(), guidance_text(rule).c_str(),
                  static_cast<long long>(a->trials),
                  static_cast<long long>(a->first_init_state), static_cast<unsigned long long>(a->seed));
      std::cout << result.to_text();
      if (!a->record.empty()) std::printf("rollouts written to %s\n", a->record.c_str());
      std::cout << eval::videos_text(videos);
    }
  });
}

}  // namespace pace::cli

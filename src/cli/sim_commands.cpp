// `pace sim ...`: list, collect, render (the embedded MuJoCo benchmark).
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "cli/dist_group.h"
#include "cli/encoder_flag.h"
#include "cli/guidance_flags.h"
#include "cli/video_flags.h"
#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"
#include "data/episode_store.h"
#include "eval/policy_action_source.h"
#include "eval/rollout_evaluation.h"
#include "eval/rollout_videos.h"
#include "eval/sharded_rollouts.h"
#include "policy/policy.h"
#include "sim/collect.h"
#include "sim/env.h"
#include "sim/png.h"
#include "sim/tasks/tasks.h"

namespace pace::cli {

namespace {

void add_list(CLI::App& sim) {
  auto* cmd = sim.add_subcommand("list", "List the benchmark's tasks: id, name, instruction, phases, step limit.\n"
                                         "Example: pace sim list --json");
  auto json = std::make_shared<bool>(false);
  cmd->add_flag("--json", *json, "print JSON instead of text");
  cmd->callback([json] {
    const auto tasks = sim::make_tasks();
    nlohmann::json out = nlohmann::json::array();
    for (size_t id = 0; id < tasks.size(); ++id) {
      const auto& t = *tasks[id];
      if (*json) {
        out.push_back({{"id", id},
                       {"name", t.name()},
                       {"instruction", t.instruction()},
                       {"num_phases", t.num_phases()},
                       {"phases", t.phase_names()},
                       {"step_limit", t.step_limit()}});
      } else {
        std::printf("%2zu  %-24s %d phases, %3lld steps  \"%s\"\n", id, t.name().c_str(), t.num_phases(),
                    static_cast<long long>(t.step_limit()), t.instruction().c_str());
      }
    }
    if (*json) std::cout << out.dump(2) << "\n";
  });
}

void add_collect(CLI::App& sim) {
  auto* cmd = sim.add_subcommand(
      "collect",
      "Run a policy on the tasks and record the episodes to a store: the scripted expert (source = "
      "demo) or a trained policy checkpoint (source = rollout, outcome from the success predicate).\n"
      "Example: pace sim collect --tasks all --episodes 50 --policy expert --noise 0.3 --seed 1 "
      "--obs state --out demos.h5\n"
      "Example: pace sim collect --tasks 0,3 --episodes 20 --policy policy.pt --guidance prcfg "
      "--round 1 --out round1.h5\n"
      "Example: pace sim collect --tasks 0 --episodes 4 --policy expert --noise 0.3 --out d.h5 --video "
      "videos");
  struct Args {
    std::string tasks = "all", policy = "expert", obs = "auto", out, encoder;
    int64_t episodes = 10, first_init_state = 0, round = 0;
    double noise = 0.0;
    uint64_t seed = 0;
    int image_size = 0;
    size_t threads = 0, envs = 0;
  };
  auto a = std::make_shared<Args>();
  auto video = std::make_shared<VideoFlags>();
  auto guidance = std::make_shared<GuidanceFlags>();
  cmd->add_option("--tasks", a->tasks, "all, or comma-separated task ids / names")->capture_default_str();
  cmd->add_option("--episodes", a->episodes, "episodes per task")->capture_default_str();
  cmd->add_option("--policy", a->policy, "expert, or a policy checkpoint (.pt) from `pace policy train`")
      ->capture_default_str();
  cmd->add_option("--noise", a->noise, "expert noise, 0 = noiseless")->capture_default_str();
  add_guidance_flags(cmd, *guidance, "policy only: ");
  cmd->add_option("--seed", a->seed, "seed of the episodes' noise")->capture_default_str();
  cmd->add_option("--obs", a->obs, "auto (state for the expert, what a policy reads), state, rgb or state+rgb")
      ->capture_default_str();
  cmd->add_option("--image-size", a->image_size, "square image size for rgb, 8..128, 0 = the policy's or 64")
      ->capture_default_str();
  cmd->add_option("--first-init-state", a->first_init_state, "init state of each task's first episode")
      ->capture_default_str();
  cmd->add_option("--round", a->round, "round number stored with every episode")->capture_default_str();
  add_encoder_flag(cmd, a->encoder);
  cmd->add_option("--threads", a->threads, "worker threads, 0 = all cores")->capture_default_str();
  cmd->add_option("--envs", a->envs, "environments per task, 0 = as many as threads (expert) or min(episodes, 8) "
                                     "(policy, so results do not depend on --threads)")
      ->capture_default_str();
  cmd->add_option("--out", a->out, "output store (.h5), written atomically")->required();
  add_video_flags(cmd, *video);
  cmd->callback([a, video, guidance] {
    const bool expert = a->policy == "expert";
    if (a->noise < 0 || !(a->noise <= 10)) throw Error("--noise must be in [0, 10]");
    if (!expert && a->noise != 0) throw Error("--noise applies to the expert only", {a->policy, "", "--noise"});
    if (expert && !a->encoder.empty()) throw Error("--encoder applies to a policy checkpoint", {"", "", "--encoder"});
    if (expert && guidance->any()) {
      throw Error("--guidance and --eta* apply to a policy checkpoint, not the expert", {"", "", "--guidance"});
    }
    sim::CollectOptions options;
    options.task_ids = sim::parse_task_list(a->tasks);
    std::unique_ptr<sim::RolloutFilmer> filmer;  // none without --video: no video work at all
    if (sim::VideoSettings vs = video_settings(*video); !vs.dir.empty()) {
      filmer = std::make_unique<sim::RolloutFilmer>(std::move(vs));
    }
    options.episodes_per_task = a->episodes;
    options.first_init_state = a->first_init_state;
    options.seed = a->seed;
    options.num_threads = a->threads;
    options.num_envs = a->envs;
    sim::ActionSourceFactory factory;
    std::shared_ptr<const Policy> policy;
    if (expert) {
      options.env = eval::env_options_from_text(a->obs, a->image_size);
      sim::ExpertSettings settings;
      settings.noise = a->noise;
      factory = sim::expert_factory(settings);
    } else {
      policy = std::make_shared<const Policy>(Policy::load(a->policy));
      // The guidance of the policy's objective unless the flags say otherwise.
      const GuidanceRule rule = guidance->rule(policy->config().objective, policy->config().guidance, a->policy);
      eval::PolicyRollouts rollouts = eval::policy_rollouts(policy, rule, a->policy, a->obs, a->image_size,
                                                            encoder_from_flag(a->encoder));
      options.env = rollouts.env;
      factory = std::move(rollouts.factory);
      // A policy samples all replanning slots with one seed: fix the batch layout.
      if (options.num_envs == 0) options.num_envs = sim::policy_batch_envs(a->episodes);
      std::printf("%s (%s policy): guidance %s\n", a->policy.c_str(),
                  objective_name(policy->config().objective).c_str(), guidance_text(rule).c_str());
    }
    const auto group = join_process_group();
    ProgressBar bar("collect", static_cast<int64_t>(options.task_ids.size()) * a->episodes, speaks(group));
    auto summary = eval::collect_to_store_sharded(group.get(), a->out, options, factory, a->round, &bar, filmer.get());
    bar.finish();
    if (!speaks(group)) return;
    std::printf("%s: %lld episodes, %lld frames, %lld successful\n", a->out.c_str(),
                static_cast<long long>(summary.episodes), static_cast<long long>(summary.frames),
                static_cast<long long>(summary.successes));
    if (filmer) std::cout << eval::videos_text(filmer->write());
  });
}

void add_render(CLI::App& sim) {
  auto* cmd = sim.add_subcommand("render",
                                 "Render a task's initial scene to a PNG.\n"
                                 "Example: pace sim render --task 0 --init-state 3 --size 512 --out scene.png");
  struct Args {
    int64_t task = 0, init_state = 0;
    std::string out, camera = "agentview";
    int size = 128;
  };
  auto a = std::make_shared<Args>();
  cmd->add_option("--task", a->task, "task id")->required();
  cmd->add_option("--init-state", a->init_state, "initial state index")->capture_default_str();
  cmd->add_option("--camera", a->camera, "agentview or eye_in_hand")->capture_default_str();
  cmd->add_option("--size", a->size, "square image size, 8..512 (observations stay at most 128)")
      ->capture_default_str();
  cmd->add_option("--out", a->out, "PNG file, written atomically")->required();
  cmd->callback([a] {
    if (a->size < 8 || a->size > sim::kMaxRenderSize) {
      throw Error("--size must be in 8.." + std::to_string(sim::kMaxRenderSize), {"", "", "--size"});
    }
    sim::Env env(sim::make_task(a->task), a->task);
    env.reset(a->init_state);
    std::vector<uint8_t> rgb;
    env.render(a->camera, a->size, rgb);
    sim::write_png(a->out, a->size, a->size, rgb);
    std::printf("%s: task %lld (%s), init state %lld, %dx%d\n", a->out.c_str(), static_cast<long long>(a->task),
                env.task().name().c_str(), static_cast<long long>(a->init_state), a->size, a->size);
  });
}

}  // namespace

void add_sim_commands(CLI::App& app) {
  auto* sim = app.add_subcommand("sim", "The embedded MuJoCo benchmark");
  sim->require_subcommand(1);
  add_list(*sim);
  add_collect(*sim);
  add_render(*sim);
}

}  // namespace pace::cli

// Pretraining: see pretrain.h.
#include "loop/pretrain.h"

#include <chrono>
#include <memory>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"
#include "data/episode_store.h"
#include "eval/sharded_rollouts.h"
#include "policy/policy.h"
#include "sim/collect.h"
#include "sim/tasks/tasks.h"


namespace pace::loop {

namespace {
double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}
}  // namespace

std::string PretrainResult::to_json() const {
  nlohmann::json j = {{"episodes", episodes},           {"successes", successes},        {"frames", frames},
                      {"final_loss", final_loss},       {"collect_s", collect_s},        {"train_s", train_s},
                      {"reused_corpus", reused_corpus}, {"reused_policy", reused_policy}};
  return j.dump(2);
}

PretrainResult pretrain_policy(const LoopConfig& config, const PretrainPaths& paths, bool progress,
                               const RankSync& sync) {
  const PretrainSettings& p = config.pretrain;
  if (!p.enabled) throw Error("pretraining is disabled in this config", {"", "", "pretrain.enabled"});
  if (paths.corpus.empty() || paths.policy.empty()) throw Error("pretraining needs a corpus and a policy path");
  config.validate();  // sizes and disjoint initial states, whoever built the config

  PretrainResult result;
  auto start = std::chrono::steady_clock::now();
  progress = progress && sync.writes();
  if (sync.exists(paths.corpus)) {
    result.reused_corpus = true;
  } else {
    sim::CollectOptions o;
    o.task_ids = p.task_ids.empty() ? sim::parse_task_list("all") : p.task_ids;
    o.episodes_per_task = p.episodes_per_task;
    o.first_init_state = p.first_state;
    o.seed = p.seed;
    o.env.state = true;  // the policy's observations in the CPU-sized protocol (README: deviations)
    o.num_envs = sim::policy_batch_envs(p.episodes_per_task);
    o.num_threads = static_cast<size_t>(config.run.collect_threads);
    sim::ExpertSettings expert;
    expert.noise = p.noise;
    log().info("pretraining corpus: {} noisy-expert episodes per task (noise {}), {} tasks, init states from {}",
               p.episodes_per_task, p.noise, o.task_ids.size(), p.first_state);
    ProgressBar bar("pretrain corpus", static_cast<int64_t>(o.task_ids.size()) * o.episodes_per_task, progress);
    const sim::CollectSummary collected =
        eval::collect_to_store_sharded(sync.group().get(), paths.corpus, o, sim::expert_factory(expert), 0, &bar);
    bar.finish();
    result.episodes = collected.episodes;
    result.successes = collected.successes;
    result.frames = collected.frames;
  }
  if (result.reused_corpus) {
    EpisodeReader reader(paths.corpus);
    for (const auto& info : reader.episodes()) {
      ++result.episodes;
      result.successes += info.success ? 1 : 0;
      result.frames += info.num_samples;
    }
  }
  result.collect_s = seconds_since(start);

  start = std::chrono::steady_clock::now();
  if (sync.exists(paths.policy)) {
    result.reused_policy = true;
  } else {
    PolicyTrainRequest request;
    request.data_path = paths.corpus;
    request.config = config.policy;
    request.config.objective = PolicyObjective::kSft;
    request.config.steps = p.steps;
    request.config.lr_schedule = p.lr_schedule;
    request.config.seed = static_cast<int64_t>(p.seed);
    request.config.threads = config.run.threads;
    request.progress_bar = progress;
    request.group = sync.group();
    log().info("pretraining: multi-task SFT policy, {} steps on {} episodes", p.steps, result.episodes);
    PolicyTrainSummary summary;
    Policy policy = Policy::train_files(request, &summary);
    sync.on_root("saving the pretrained policy", [&] { policy.save(paths.policy); });
    result.final_loss = summary.log.empty() ? 0.0 : summary.log.back().loss;
  }
  result.train_s = seconds_since(start);
  if (!paths.summary.empty() && !sync.exists(paths.summary)) {
    sync.on_root("writing " + paths.summary,
                 [&] { write_text_file_atomically(paths.summary, result.to_json() + "\n"); });
  }
  return result;
}

}  // namespace pace::loop

// The iterative loop (paper, "Iterative loop"): see loop.h for the steps and the run folder.
// Every step reads its inputs from the run folder and writes one artefact atomically, so an
// uninterrupted run and a resumed one take exactly the same path through the same files.
#include "loop/loop.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"
#include "credit/credit_labels.h"
#include "critic/critic.h"
#include "critic/critic_metrics.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "eval/policy_action_source.h"
#include "loop/loop_eval.h"
#include "loop/pretrain.h"
#include "nn/torch_runtime.h"
#include "policy/policy.h"
#include "policy/router.h"
#include "sim/action_source.h"
#include "sim/collect.h"
#include "sim/tasks/tasks.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pace::loop {

std::string seed_dir_name(int64_t seed) { return "seed_" + std::to_string(seed); }

std::string shared_round0_dir(const std::string& run_dir, int64_t seed) {
  return (fs::path(run_dir) / "shared" / seed_dir_name(seed) / "round_0").string();
}

std::string method_round_dir(const std::string& run_dir, const std::string& method, int64_t seed, int round) {
  if (round == 0) return shared_round0_dir(run_dir, seed);
  return (fs::path(run_dir) / method / seed_dir_name(seed) / ("round_" + std::to_string(round))).string();
}

GuidanceRule guidance_for(PolicyObjective objective, const GuidanceRule& base) {
  GuidanceRule rule = base;
  switch (objective) {
    case PolicyObjective::kSft: rule.kind = GuidanceKind::kNone; break;
    case PolicyObjective::kPrcfg:
    case PolicyObjective::kRecap: rule.kind = GuidanceKind::kPositive; break;
    case PolicyObjective::kFacd: rule.kind = GuidanceKind::kFacd; break;
  }
  return rule;
}

namespace {

bool exists(const std::string& p) { return fs::exists(p); }
std::string join(const std::string& a, const std::string& b) { return (fs::path(a) / b).string(); }

// Seeds of the steps, derived from the training seed and the round so that methods sharing
// a seed share round 0 and differ only in what they do with it.
uint64_t step_seed(int64_t seed, int round, uint64_t salt) {
  return sim::episode_seed(static_cast<uint64_t>(seed) * 7919u + salt, round, 0);
}

class Runner {
 public:
  Runner(LoopConfig config, std::string run_dir, bool progress)
      : c_(std::move(config)), run_(std::move(run_dir)), progress_(progress) {
    env_.state = true;  // state observations only: the CPU-sized protocol (no images)
  }

  void run_method_seed(const std::string& method, int64_t seed);
  void pretrain();
  void round0(int64_t seed);

 private:
  sim::CollectOptions collect_options(int64_t per_task, int64_t first_state, uint64_t seed) const {
    sim::CollectOptions o;
    o.task_ids = c_.sim.task_ids;
    o.episodes_per_task = per_task;
    o.first_init_state = first_state;
    o.seed = seed;
    o.env = env_;
    // A fixed number of environments per task: the policy samples a batch per control step,
    // so the batch layout (and hence the result) must not depend on the thread count.
    o.num_envs = static_cast<size_t>(std::min<int64_t>(per_task, 8));
    o.num_threads = static_cast<size_t>(c_.run.collect_threads);
    return o;
  }

  // Collects with `factory` into `path` (atomic), stamping the round.
  sim::CollectSummary collect_to(const std::string& path, const sim::CollectOptions& o,
                                 const sim::ActionSourceFactory& factory, int round, const std::string& label) {
    EpisodeWriter writer = EpisodeWriter::create(path, sim::sim_env_args(o.env));
    ProgressBar bar(label, static_cast<int64_t>(o.task_ids.size()) * o.episodes_per_task, progress_);
    auto summary = sim::collect_episodes(
        o, factory,
        [&](const Episode& e) {
          Episode copy = e;
          copy.info.round = round;
          writer.add(copy);
        },
        &bar);
    bar.finish();
    writer.commit();
    return summary;
  }

  sim::ActionSourceFactory expert_factory(double noise) const {
    sim::ExpertSettings settings;
    settings.noise = noise;
    return [settings](const std::vector<const sim::Env*>& envs) {
      return std::make_unique<sim::ExpertActionSource>(envs, settings);
    };
  }

  PolicyConfig policy_config(PolicyObjective objective, int64_t seed, int round) const {
    PolicyConfig p = c_.policy;
    p.objective = objective;
    p.seed = static_cast<int64_t>(step_seed(seed, round, 11) & 0x7fffffffffffll);
    p.threads = c_.run.threads;
    if (round > 0 && c_.run.distill_steps > 0) p.steps = c_.run.distill_steps;
    return p;
  }

  void evaluate_policy(const std::string& policy_path, const std::string& eval_path, const std::string& method,
                       int64_t seed, int round, const std::string& record_path) {
    auto policy = std::make_shared<const Policy>(Policy::load(policy_path));
    GuidanceRule rule = guidance_for(policy->config().objective, c_.policy.guidance);
    auto o = collect_options(c_.eval.states_per_task, c_.eval.first_state, c_.eval.seed);
    EvalRecord record;
    record.method = method;
    record.seed = seed;
    record.round = round;
    record.guidance = guidance_name(rule.kind);
    record.objective = objective_name(policy->config().objective);
    std::unique_ptr<EpisodeWriter> writer;
    if (!record_path.empty()) writer = std::make_unique<EpisodeWriter>(EpisodeWriter::create(record_path, sim::sim_env_args(o.env)));
    ProgressBar bar("eval " + method + " r" + std::to_string(round), static_cast<int64_t>(o.task_ids.size()) * o.episodes_per_task,
                    progress_);
    sim::collect_episodes(o, eval::make_policy_action_source_factory(policy, rule, policy_path),
                          [&](const Episode& e) {
                            TaskEval& t = record.tasks[e.info.task_id];
                            t.name = e.info.task_name;
                            t.success.push_back(e.info.success ? 1 : 0);
                            t.length.push_back(e.length());
                            if (writer) writer->add(e);
                          },
                          &bar);
    bar.finish();
    if (writer) writer->commit();
    record.finalize();
    write_text_file_atomically(eval_path, record.to_json().dump(2) + "\n");
    log().info("{} seed {} round {}: SR {:.3f}, AvgT {:.1f} ({})", method, seed, round, record.avg_sr, record.avg_t,
               eval_path);
  }

  // Held-out MAE, Boundary MAE (+ Fig. 1 curves) of a critic on the shared validation set.
  void critic_metrics(const std::string& critic_path, int64_t seed, const std::string& metrics_path,
                      const std::string& curves_path) {
    Critic critic = Critic::load(critic_path);
    const std::string r0 = shared_round0_dir(run_, seed);
    std::vector<CriticEpisodeResult> results;
    json curves = json::object();
    for (const std::string& file : {join(r0, "valid.h5"), join(r0, "eval_rollouts.h5")}) {
      EpisodeReader reader(file);
      critic.check_compatible(reader);
      for (const auto& info : reader.episodes()) {
        Episode e = reader.read(info.name, critic.read_options());
        auto r = critic_episode_results(critic, {&e}, file).at(0);
        // The first successful and the first failed validation episode: the paper's Figure 1.
        const char* kind = e.info.success ? "success" : "failure";
        if (!curves.contains(kind)) {
          curves[kind] = {{"file", fs::path(file).filename().string()}, {"demo", info.name},
                          {"task_id", info.task_id}, {"task_name", info.task_name},
                          {"target", r.target}, {"cost_raw", r.cost_raw}, {"cost_hat", r.cost_hat},
                          {"phase", r.phase}};
        }
        results.push_back(std::move(r));
      }
    }
    CriticMetrics metrics = compute_critic_metrics(results, c_.eval.boundary_radius);
    write_text_file_atomically(curves_path, curves.dump() + "\n");
    write_text_file_atomically(metrics_path, metrics.to_json() + "\n");
  }

  // Costs, credit (eq 10) and conditions of every episode of `train_path`.
  void label(const std::string& critic_path, const std::string& train_path, const std::string& labels_path) {
    Critic critic = Critic::load(critic_path);
    EpisodeReader reader(train_path);
    critic.check_compatible(reader);
    const RemainingCostModel& costs = critic.cost_model();
    LabelsFile labels;
    std::vector<EpisodeCredit> credits;
    for (const auto& info : reader.episodes()) {
      Episode e = reader.read(info.name, critic.read_options());
      CriticPrediction p = critic.predict({&e}, train_path).at(0);
      std::vector<double> target = costs.targets(e.info);
      std::vector<double> credit =
          credit_scores(p.cost_hat, e.info.success, costs.c_fail(e.info.task_id), costs.gamma(), c_.credit.horizon);
      EpisodeLabels& l = labels.episodes[info.name];
      l.floats["cost_target"] = std::vector<float>(target.begin(), target.end());
      l.floats["cost_raw"] = std::vector<float>(p.cost_raw.begin(), p.cost_raw.end());
      l.floats["cost_hat"] = std::vector<float>(p.cost_hat.begin(), p.cost_hat.end());
      l.floats["credit"] = std::vector<float>(credit.begin(), credit.end());
      l.ints["phase_pred"] = p.phase_pred;
      credits.push_back({info.name, e.info, std::move(credit)});
    }
    CreditLabels conditions = assign_conditions(credits, c_.credit);
    for (auto& [name, l] : labels.episodes) l.ints["condition"] = conditions.condition.at(name);
    labels.number_attrs["gamma"] = costs.gamma();
    labels.number_attrs["horizon"] = c_.credit.horizon;
    labels.number_attrs["q_pos"] = c_.credit.q_pos;
    labels.number_attrs["q_neg"] = c_.credit.q_neg;
    labels.number_attrs["rho_fail"] = c_.credit.rho_fail;
    labels.string_attrs["thresholds"] = conditions.thresholds_json();
    labels.string_attrs["cost_model"] = costs.to_json();
    labels.string_attrs["critic"] = critic_path;
    labels.string_attrs["critic_variant"] = variant_name(critic.config().variant);
    labels.string_attrs["source_data"] = train_path;
    write_labels(labels_path, labels);
  }

  void distill(const std::string& train_path, const std::string& labels_path, const std::string& init_path,
               const PolicyConfig& config, const std::string& out_path) {
    Dataset data = load_dataset(train_path);
    std::unique_ptr<LabelsFile> labels;
    if (!labels_path.empty()) labels = std::make_unique<LabelsFile>(read_labels(labels_path));
    std::unique_ptr<Policy> init;
    if (!init_path.empty()) init = std::make_unique<Policy>(Policy::load(init_path));
    Policy p = Policy::train(data, train_path, labels.get(), labels_path, config, init.get(), progress_);
    p.save(out_path);
  }

  LoopConfig c_;
  std::string run_;
  bool progress_;
  sim::EnvOptions env_;
};

// The pretrained base policy, once per run folder (see pretrain.h): every seed's round 0
// fine-tunes the same checkpoint, as every method of the paper starts from one pi0.5.
void Runner::pretrain() {
  if (!c_.pretrain.enabled) return;
  const std::string dir = pretrain_dir(run_);
  fs::create_directories(dir);
  PretrainPaths paths{join(dir, "corpus.h5"), pretrain_policy_path(run_), join(dir, "pretrain.json")};
  if (exists(paths.policy) && exists(paths.summary)) return;
  PretrainResult r = pretrain_policy(c_, paths, progress_);
  log().info("pretraining: {} episodes ({} successes), loss {:.4f}, {:.0f} s + {:.0f} s", r.episodes, r.successes,
             r.final_loss, r.collect_s, r.train_s);
}

void Runner::round0(int64_t seed) {
  const std::string dir = shared_round0_dir(run_, seed);
  fs::create_directories(dir);
  const std::string demos = join(dir, "demos.h5"), valid = join(dir, "valid.h5"), policy = join(dir, "policy.pt");
  const std::string eval_path = join(dir, "eval.json"), eval_rollouts = join(dir, "eval_rollouts.h5");
  if (!exists(demos)) {
    log().info("seed {} round 0: {} noisy-expert demos per task", seed, c_.sim.demos_per_task);
    collect_to(demos, collect_options(c_.sim.demos_per_task, 0, step_seed(seed, 0, 1)), expert_factory(c_.sim.demo_noise), 0,
               "demos");
  }
  if (!exists(valid)) {
    collect_to(valid, collect_options(c_.sim.valid_demos_per_task, LoopConfig::kValidFirstState, step_seed(seed, 0, 2)),
               expert_factory(c_.sim.valid_noise), 0, "validation");
  }
  if (!exists(policy)) {
    // The paper's SFT row: the pretrained policy fine-tuned on the demonstrations.
    const std::string init = c_.pretrain.enabled ? pretrain_policy_path(run_) : "";
    log().info("seed {} round 0: SFT policy on the demonstrations{}", seed, init.empty() ? "" : " from " + init);
    distill(demos, "", init, policy_config(PolicyObjective::kSft, seed, 0), policy);
  }
  // The round-0 evaluation episodes are kept: they join the critics' validation set.
  if (!exists(eval_path)) evaluate_policy(policy, eval_path, "sft", seed, 0, eval_rollouts);
}

void Runner::run_method_seed(const std::string& method, int64_t seed) {
  if (method == "sft") return;  // the round-0 policy: its evaluation is the shared round 0's
  const std::string r0 = shared_round0_dir(run_, seed);
  const std::string demos = join(r0, "demos.h5");
  std::vector<std::string> buffer = {demos};  // D_R = demos + Delta_1..Delta_R
  for (int round = 1; round <= c_.run.rounds; ++round) {
    const std::string prev = join(method_round_dir(run_, method, seed, round - 1), "policy.pt");
    const std::string dir = method_round_dir(run_, method, seed, round);
    fs::create_directories(dir);
    const std::string rollouts = join(dir, "rollouts.h5"), critic_path = join(dir, "critic.pt");
    const std::string train = join(dir, "train.h5"), labels = join(dir, "labels.h5");
    const std::string router = join(dir, "router.json"), policy = join(dir, "policy.pt");
    const std::string eval_path = join(dir, "eval.json");

    // 1. Delta_R: the incoming policy on this round's training initial states.
    if (!exists(rollouts)) {
      auto incoming = std::make_shared<const Policy>(Policy::load(prev));
      GuidanceRule rule = guidance_for(incoming->config().objective, c_.policy.guidance);
      log().info("{} seed {} round {}: collecting Delta_R", method, seed, round);
      collect_to(rollouts,
                 collect_options(c_.sim.rollouts_per_task, c_.rollout_first_state(round), step_seed(seed, round, 3)),
                 eval::make_policy_action_source_factory(incoming, rule, prev), round, "rollouts " + method);
    }
    buffer.push_back(rollouts);
    // Incoming success rate per task, from Delta_R (the router's input).
    std::map<int64_t, double> task_sr;
    {
      EpisodeReader reader(rollouts);
      std::map<int64_t, std::pair<int64_t, int64_t>> counts;
      for (const auto& info : reader.episodes()) {
        counts[info.task_id].first += info.success ? 1 : 0;
        counts[info.task_id].second += 1;
      }
      for (const auto& [task, n] : counts) task_sr[task] = static_cast<double>(n.first) / n.second;
    }

    // 2. Training set of the distillation: demos (protected positives) + Delta_R; filtered
    // BC keeps the demos and every successful rollout so far.
    if (!exists(train)) {
      Dataset out = load_dataset(demos);
      out.info.masks.clear();
      const size_t first = method == "filtered-bc" ? 1 : buffer.size() - 1;
      for (size_t i = first; i < buffer.size(); ++i) {
        Dataset d = load_dataset(buffer[i]);
        for (auto& e : d.episodes) {
          if (method == "filtered-bc" && !e.info.success) continue;
          out.episodes.push_back(std::move(e));
        }
      }
      save_dataset(train, out);
    }

    PolicyObjective objective = PolicyObjective::kSft;
    if (method_uses_critic(method)) {
      // 3. Critic on D_R.
      if (!exists(critic_path)) {
        CriticConfig cc = c_.critic;
        cc.variant = method_critic_variant(method);
        cc.seed = static_cast<int64_t>(step_seed(seed, round, 5) & 0x7fffffffffffll);
        cc.threads = c_.run.threads;
        log().info("{} seed {} round {}: critic ({}) on {} stores", method, seed, round, variant_name(cc.variant),
                   buffer.size());
        Critic::train_files(buffer, cc, progress_).save(critic_path);
      }
      const std::string metrics = join(dir, "critic_metrics.json"), curves = join(dir, "curves.json");
      if (!exists(metrics)) critic_metrics(critic_path, seed, metrics, curves);
      // 4. Credit labels on the training set.
      if (!exists(labels)) label(critic_path, train, labels);
      // 5. The objective: ReCAP's, or the router's choice from the incoming success rate.
      if (method == "recap") {
        objective = PolicyObjective::kRecap;
      } else {
        if (!exists(router)) {
          RouterDecision d = route_objective(task_sr, c_.router, round);
          write_text_file_atomically(router, d.to_json() + "\n");
          log().info("{} seed {} round {}: router {}", method, seed, round, d.reason);
        }
        objective = RouterDecision::from_json(read_text_file(router)).choice;
      }
    }

    // 6. Distillation from the incoming checkpoint.
    const std::string labels_for_policy = objective_needs_labels(objective) ? labels : "";
    if (!exists(policy)) {
      log().info("{} seed {} round {}: distilling ({})", method, seed, round, objective_name(objective));
      distill(train, labels_for_policy, prev, policy_config(objective, seed, round), policy);
    }
    // 7. Evaluation on the fixed evaluation states.
    if (!exists(eval_path)) evaluate_policy(policy, eval_path, method, seed, round, "");

    // Curriculum ablation (paper Table 3): both objectives from the same incoming checkpoint,
    // Delta_R, labels and update budget; the loop goes on with the router's choice.
    if (c_.run.curriculum_ablation && method_uses_router(method)) {
      for (PolicyObjective alt : {PolicyObjective::kPrcfg, PolicyObjective::kFacd}) {
        const std::string adir = join(dir, "curriculum_" + objective_name(alt));
        fs::create_directories(adir);
        const std::string ap = join(adir, "policy.pt"), ae = join(adir, "eval.json");
        if (alt == objective) {
          // The router's choice is the loop's own policy: same inputs, same result.
          if (!exists(ae)) write_text_file_atomically(ae, read_text_file(eval_path));
          continue;
        }
        if (!exists(ap)) distill(train, labels, prev, policy_config(alt, seed, round), ap);
        if (!exists(ae)) evaluate_policy(ap, ae, method + "/" + objective_name(alt), seed, round, "");
      }
    }
  }
}

}  // namespace

void run_loop(const LoopOptions& options) {
  const std::string text = read_text_file(options.config_path);
  LoopConfig config = LoopConfig::from_string(text, options.config_path);
  std::vector<std::string> methods = options.methods.empty() ? config.run.methods : options.methods;
  for (const auto& m : methods) check_method(m, "--methods");
  if (options.out_dir.empty()) throw Error("an output folder is needed", {"", "", "--out"});

  const std::string stored_config = join(options.out_dir, "config.toml");
  const std::string stored_hash = join(options.out_dir, "config.hash");
  const std::string hash = config_hash(text);
  if (exists(stored_hash)) {
    std::string old = read_text_file(stored_hash);
    while (!old.empty() && (old.back() == '\n' || old.back() == ' ')) old.pop_back();
    if (!options.resume) {
      throw Error("the run folder already holds a run; pass --resume to continue it, or choose another --out",
                  {options.out_dir, "", "--out"});
    }
    if (old != hash) {
      throw Error("the run folder was made from another config (hash " + old + ", this config " + hash + ")",
                  {stored_config, "", "--resume"});
    }
  } else {
    if (fs::exists(options.out_dir) && !fs::is_empty(options.out_dir)) {
      throw Error("the folder exists and is not a run folder of pace loop; choose another --out", {options.out_dir, "", "--out"});
    }
    fs::create_directories(options.out_dir);
    write_text_file_atomically(stored_config, text);
    write_text_file_atomically(stored_hash, hash + "\n");  // written last: the folder is a run now
  }
  add_log_file(join(options.out_dir, "pace.log"));
  set_torch_threads(config.run.threads);
  log().info("pace loop: {} -> {} (methods {}, {} tasks, {} rounds, {} seeds, config {}){}", options.config_path,
             options.out_dir, methods.size(), config.sim.task_ids.size(), config.run.rounds, config.run.seeds.size(),
             hash, options.resume ? ", resuming" : "");
  const auto start = std::chrono::steady_clock::now();
  Runner runner(config, options.out_dir, options.progress);
  runner.pretrain();
  for (int64_t seed : config.run.seeds) {
    runner.round0(seed);
    for (const auto& m : methods) runner.run_method_seed(m, seed);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  // The methods run, for `pace report`.
  json done = {{"methods", methods}, {"seconds", seconds}};
  write_text_file_atomically(join(options.out_dir, "loop_done.json"), done.dump(2) + "\n");
  log().info("pace loop finished in {}", format_duration(seconds));
}

}  // namespace pace::loop

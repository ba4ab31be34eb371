// The iterative loop (paper, "Iterative loop"): see loop.h for the steps and the run folder.
// Every step reads its inputs from the run folder and writes one artefact atomically, so an
// uninterrupted run and a resumed one take exactly the same path through the same files.
#include "loop/loop.h"

#include <chrono>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/log.h"
#include "core/log_file.h"
#include "core/progress.h"
#include "credit/credit_labelling.h"
#include "credit/cross_fitting.h"
#include "credit/outcome_credit.h"
#include "credit/phase_progress_credit.h"
#include "credit/sharded_labelling.h"
#include "critic/critic.h"
#include "critic/critic_metrics.h"
#include "critic/sharded_critic_results.h"
#include "data/episode_store.h"
#include "data/labels_store.h"
#include "dist/process_group.h"
#include "eval/credit_eval.h"
#include "eval/policy_action_source.h"
#include "eval/rollout_evaluation.h"
#include "eval/rollout_videos.h"
#include "eval/sharded_rollouts.h"
#include "loop/machine_record.h"
#include "loop/methods.h"
#include "loop/pretrain.h"
#include "loop/rank_sync.h"
#include "nn/compute_kernels.h"
#include "nn/torch_runtime.h"
#include "policy/policy.h"
#include "policy/router.h"
#include "sim/collect.h"
#include "sim/replay.h"
#include "sim/rollout_video.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pace::loop {

namespace {

std::string join(const std::string& a, const std::string& b) { return (fs::path(a) / b).string(); }

// A byte copy under a temporary name, renamed when complete.
void copy_file_atomically(const std::string& from, const std::string& to) {
  AtomicFile out(to);
  std::error_code error;
  fs::copy_file(from, out.temp_path(), fs::copy_options::overwrite_existing, error);
  if (error) throw Error("cannot copy " + from + ": " + error.message(), {to, "", ""});
  out.commit();
}

// Seeds of the steps, derived from the training seed and the round so that methods sharing
// a seed share round 0 and differ only in what they do with it.
uint64_t step_seed(int64_t seed, int round, uint64_t salt) {
  return sim::episode_seed(static_cast<uint64_t>(seed) * 7919u + salt, round, 0);
}

// The artefacts of round R >= 1 of a method (loop.h), and the incoming policy.
struct RoundPaths {
  std::string dir, incoming_policy, rollouts, critic, cross_fit, critic_metrics, curves, train, labels, router, policy,
      eval, credit_eval, eval_rollouts;
  RoundPaths(const std::string& run, const std::string& method, int64_t seed, int round)
      : dir(method_round_dir(run, method, seed, round)),
        incoming_policy(round_file(method_round_dir(run, method, seed, round - 1), kPolicyFile)),
        rollouts(join(dir, "rollouts.h5")),
        critic(join(dir, "critic.pt")),
        cross_fit(join(dir, "critic.folds.json")),  // [credit] cross_fit: critic.fold<f>.pt beside it
        critic_metrics(round_file(dir, kCriticMetricsFile)),
        curves(round_file(dir, kCurvesFile)),
        train(join(dir, "train.h5")),
        labels(join(dir, "labels.h5")),
        router(round_file(dir, kRouterFile)),
        policy(round_file(dir, kPolicyFile)),
        eval(round_file(dir, kEvalFile)),
        credit_eval(round_file(dir, kCreditEvalFile)),
        eval_rollouts(round_file(dir, kEvalRolloutsFile)) {}
};

// Success rate per task of the episodes in a store.
std::map<int64_t, double> task_success_rates(const std::string& store) {
  EpisodeReader reader(store);
  std::map<int64_t, std::pair<int64_t, int64_t>> counts;
  for (const auto& info : reader.episodes()) {
    counts[info.task_id].first += info.success ? 1 : 0;
    counts[info.task_id].second += 1;
  }
  std::map<int64_t, double> out;
  for (const auto& [task, n] : counts) out[task] = static_cast<double>(n.first) / n.second;
  return out;
}

// Every rank of a multi-process loop runs the same Runner: the decisions (what exists, what
// the router chose) are rank 0's, shared; collections and evaluations are sharded over the
// ranks and training is data-parallel; rank 0 alone writes (RankSync::on_root) and the
// others wait for it. In one process each of those is the plain step.
class Runner {
 public:
  Runner(LoopConfig config, std::string run_dir, bool progress, RankSync sync)
      : c_(std::move(config)),
        run_(std::move(run_dir)),
        progress_(progress && sync.writes()),
        sync_(std::move(sync)) {
    // obs/state is always recorded: the policy reads it (a documented deviation) and the
    // privileged phase / progress targets come from the simulator with it. Cameras only
    // where the critic's (or the policy's) keys need them ([observations]).
    env_.state = true;
    env_.agentview_rgb = c_.render_agentview();
    env_.eye_in_hand_rgb = c_.render_eye_in_hand();
    if (env_.agentview_rgb || env_.eye_in_hand_rgb) env_.image_size = static_cast<int>(c_.observations.image_size);
  }

  // The frozen visual encoder of obs/features, once per run folder.
  void train_feature_encoder();
  void train_feature_encoder_on(const std::string& corpus, const std::string& model, const std::string& summary_path);

  void pretrain();
  void round0(int64_t seed);
  void run_method_seed(const MethodSpec& method, int64_t seed);

 private:
  // Steps of a round, in order.
  void collect_rollouts(const MethodSpec& method, int64_t seed, int round, const RoundPaths& p);
  void build_training_set(const MethodSpec& method, const std::vector<std::string>& buffer, const RoundPaths& p);
  void write_training_set(const MethodSpec& method, const std::vector<std::string>& buffer, const RoundPaths& p);
  void train_critic(const MethodSpec& method, int64_t seed, int round, const std::vector<std::string>& buffer,
                    const RoundPaths& p);
  void evaluate_credit(const MethodSpec& method, int64_t seed, int round, const RoundPaths& p);
  PolicyObjective choose_objective(const MethodSpec& method, int64_t seed, int round, const RoundPaths& p);
  void curriculum_ablation(const MethodSpec& method, int64_t seed, int round, PolicyObjective chosen,
                           const RoundPaths& p);
  // [eval] videos: only the first training seed's round 0 and last round are filmed.
  bool films(int64_t seed, int round) const {
    return c_.eval.videos && seed == c_.run.seeds.front() && (round == 0 || round == c_.run.rounds);
  }
  void film_evaluation(const std::string& label, const std::string& round_dir, const std::string& episodes,
                       const std::string& critic_path);

  sim::CollectOptions collect_options(int64_t per_task, int64_t first_state, uint64_t seed) const {
    sim::CollectOptions o;
    o.task_ids = c_.sim.task_ids;
    o.episodes_per_task = per_task;
    o.first_init_state = first_state;
    o.seed = seed;
    o.env = env_;
    // A fixed number of environments per task: the policy samples a batch per control step,
    // so the batch layout (and hence the result) must not depend on the thread count.
    o.num_envs = sim::policy_batch_envs(per_task);
    o.num_threads = static_cast<size_t>(c_.run.collect_threads);
    return o;
  }

  // Collects with `factory` into `path` (atomic), stamping the round; with obs/features added
  // when the critic reads them.
  void collect_to(const std::string& path, const sim::CollectOptions& o, const sim::ActionSourceFactory& factory,
                  int round, const std::string& label) {
    ProgressBar bar(label, static_cast<int64_t>(o.task_ids.size()) * o.episodes_per_task, progress_);
    if (!c_.critic_reads_features()) {
      eval::collect_to_store_sharded(sync_.group().get(), path, o, factory, round, &bar);
      bar.finish();
      return;
    }
    const std::string raw = frames_path(path);
    eval::collect_to_store_sharded(sync_.group().get(), raw, o, factory, round, &bar);
    bar.finish();
    sync_.on_root("adding features to " + path, [&] { add_features(raw, path); });
  }

  // Whether a step's artefact exists, as rank 0 sees it (every rank asks alike).
  bool done(const std::string& path) const { return sync_.exists(path); }
  // [credit] cross_fit applies to the critic's own credit (not to credit from elsewhere).
  bool cross_fits(const MethodSpec& method) const {
    return c_.credit.cross_fit >= 2 && method.critic && method.credit_origin == CreditOrigin::kCritic;
  }
  CriticConfig critic_config(const MethodSpec& method, int64_t seed, int round) const {
    CriticConfig cc = c_.critic;
    cc.variant = *method.critic;
    cc.seed = static_cast<int64_t>(step_seed(seed, round, 5) & 0x7fffffffffffll);
    cc.threads = c_.run.threads;
    return cc;
  }

  // Where a store's camera frames wait for their features: `path` appears only complete, with
  // features; a kill in between leaves the frames file, which the next run collects again.
  static std::string frames_path(const std::string& path) { return path + ".frames.h5"; }

  // The run folder's frozen visual encoder, loaded on first use.
  const nn::VisualFeatureEncoder& encoder() {
    if (!encoder_) encoder_ = std::make_unique<nn::VisualFeatureEncoder>(nn::VisualFeatureEncoder::load(encoder_path(run_)));
    return *encoder_;
  }

  // obs/features of the store `frames` written to `path` (atomic), then `frames` removed.
  void add_features(const std::string& frames, const std::string& path) {
    nn::add_visual_features(encoder(), frames, path, c_.observations.keep_images);
    fs::remove(frames);
  }

  sim::ActionSourceFactory expert(double noise) const {
    sim::ExpertSettings settings;
    settings.noise = noise;
    return sim::expert_factory(settings);
  }

  PolicyConfig policy_config(PolicyObjective objective, int64_t seed, int round) const {
    PolicyConfig p = c_.policy;
    p.objective = objective;
    p.seed = static_cast<int64_t>(step_seed(seed, round, 11) & 0x7fffffffffffll);
    p.threads = c_.run.threads;
    if (round > 0 && c_.run.distill_steps > 0) p.steps = c_.run.distill_steps;
    return p;
  }

  // What a recorded evaluation keeps of its episodes.
  enum class Record {
    kNone,
    kActions,       // actions and state, for videos: the filmed episodes are rendered on replay
    kCriticFrames,  // + the critic's cameras (and obs/features): the critics' validation set
  };

  // The policy on the fixed evaluation states, with the guidance of its objective.
  void evaluate_policy(const std::string& policy_path, const std::string& eval_path, const std::string& method,
                       int64_t seed, int round, const std::string& record_path, Record record) {
    auto policy = std::make_shared<const Policy>(Policy::load(policy_path));
    const GuidanceRule rule = guidance_for(policy->config().objective, policy->config().guidance);
    eval::RolloutEvalOptions o =
        loop_evaluation_options(c_, c_.eval.first_state, c_.eval.states_per_task, c_.eval.seed);
    // An evaluation that keeps the critic's frames renders the critic's cameras too.
    if (record == Record::kCriticFrames) o.env = env_;
    const bool with_features = record == Record::kCriticFrames && c_.critic_reads_features();
    o.round = round;
    ProgressBar bar("eval " + method + " r" + std::to_string(round),
                    static_cast<int64_t>(o.task_ids.size()) * o.trials_per_task, progress_);
    const std::string recorded = with_features ? frames_path(record_path)
                                 : record == Record::kNone ? ""
                                                           : record_path;
    eval::EvalResult r = eval::evaluate_rollouts_sharded(
        sync_.group().get(), o, eval::make_policy_action_source_factory(policy, rule, policy_path), &bar, recorded);
    bar.finish();
    sync_.on_root("writing " + eval_path, [&] {
      if (with_features) add_features(frames_path(record_path), record_path);
      r.method = method;
      r.training_seed = seed;
      r.round = round;
      r.objective = objective_name(policy->config().objective);
      r.guidance = guidance_name(rule.kind);
      write_text_file_atomically(eval_path, json::parse(r.to_json()).dump(2) + "\n");
      log().info("{} seed {} round {}: SR {:.3f}, AvgT {:.1f} ({})", method, seed, round, r.success_rate,
                 r.avg_t_steps, eval_path);
    });
  }

  // Held-out MAE, Boundary MAE (+ Fig. 1 curves) of a critic on the shared validation set.
  // Across ranks each evaluates its block of the episodes (critic/sharded_critic_results.h);
  // rank 0 writes.
  void critic_metrics(const std::string& critic_path, int64_t seed, const std::string& metrics_path,
                      const std::string& curves_path) {
    const Critic critic = Critic::load(critic_path);
    const std::string r0 = shared_round0_dir(run_, seed);
    std::vector<StoredEpisode> episodes;
    std::vector<EpisodeInfo> infos;
    for (const std::string& file : {join(r0, "valid.h5"), join(r0, "eval_rollouts.h5")}) {
      EpisodeReader reader(file);
      critic.check_compatible(reader);
      for (const auto& info : reader.episodes()) {
        episodes.push_back({file, info.name});
        infos.push_back(info);
      }
    }
    std::vector<CriticEpisodeResult> results = critic_stored_results(sync_.group().get(), critic, episodes);
    sync_.on_root("writing " + metrics_path, [&] {
      json curves = json::object();
      for (size_t i = 0; i < results.size(); ++i) {
        // The first successful and the first failed validation episode: the paper's Figure 1.
        const CriticEpisodeResult& r = results[i];
        const EpisodeInfo& info = infos[i];
        const char* kind = info.success ? "success" : "failure";
        if (!curves.contains(kind)) {
          curves[kind] = {{"file", fs::path(episodes[i].file).filename().string()},
                          {"demo", info.name},
                          {"task_id", info.task_id},
                          {"task_name", info.task_name},
                          {"target", r.target},
                          {"cost_raw", r.cost_raw},
                          {"cost_hat", r.cost_hat},
                          {"phase", r.phase}};
        }
      }
      CriticMetrics metrics = compute_critic_metrics(results, c_.eval.boundary_radius);
      write_text_file_atomically(curves_path, curves.dump() + "\n");
      write_text_file_atomically(metrics_path, metrics.to_json() + "\n");
    });
  }

  // Across ranks each labels its block of episodes (credit/sharded_labelling.h); rank 0 writes.
  // A method whose credit comes from elsewhere (methods.h CreditOrigin) replaces the critic's.
  // With [credit] cross_fit, rank 0 labels each episode with its fold's critic.
  void label(const MethodSpec& method, const RoundPaths& p) {
    const std::string &critic_path = p.critic, &train_path = p.train, &labels_path = p.labels;
    const Critic critic = Critic::load(critic_path);
    CreditConfig credit = c_.credit;
    if (method.credit_origin == CreditOrigin::kCriticHeads) credit.source = CreditSource::kPhaseProgress;
    CreditLabelling l;
    if (!cross_fits(method)) l = label_episodes_sharded(sync_.group().get(), critic, critic_path, train_path, credit);
    sync_.on_root("writing " + labels_path, [&] {
      if (cross_fits(method)) l = label_cross_fitted(CrossFit::read(p.cross_fit), p.cross_fit, train_path, c_.credit);
      if (method.credit_origin == CreditOrigin::kPrivileged) {
        use_privileged_progress_credit(l, train_path, c_.credit, critic.cost_model());
      } else if (method.credit_origin == CreditOrigin::kOutcome) {
        use_outcome_credit(l, train_path, c_.credit);
      }
      write_labels(labels_path, l.labels);
    });
  }

  void distill(const std::string& train_path, const std::string& labels_path, const std::string& init_path,
               const PolicyConfig& config, const std::string& out_path) {
    PolicyTrainRequest request;
    request.data_path = train_path;
    request.labels_path = labels_path;
    request.init_path = init_path;
    request.config = config;
    request.progress_bar = progress_;
    request.group = sync_.group();
    Policy policy = Policy::train_files(request);
    sync_.on_root("saving " + out_path, [&] { policy.save(out_path); });
  }

  LoopConfig c_;
  std::string run_;
  bool progress_;  // drawn by the writing rank only
  RankSync sync_;
  sim::EnvOptions env_;
  std::unique_ptr<nn::VisualFeatureEncoder> encoder_;  // loaded on first use
};

// The encoder corpus: noisy-expert episodes of the pretraining tasks at the pretraining
// states (disjoint from every training, validation and evaluation state: LoopConfig::validate),
// with the cameras the critic's features are computed from.
void Runner::train_feature_encoder() {
  if (!c_.critic_reads_features()) return;
  const std::string model = encoder_path(run_), summary_path = encoder_summary_path(run_);
  if (done(model) && done(summary_path)) return;
  fs::create_directories(pretrain_dir(run_));
  const std::string corpus = encoder_corpus_path(run_);
  sim::CollectOptions o = collect_options(c_.features.episodes_per_task, c_.pretrain.first_state, c_.pretrain.seed ^ 0xfea7);
  o.task_ids = c_.pretrain.task_ids;
  o.env.agentview_rgb = true;  // the encoder's camera
  if (!done(corpus)) {
    log().info("visual encoder: corpus of {} noisy-expert episodes per task", c_.features.episodes_per_task);
    ProgressBar bar("encoder corpus", static_cast<int64_t>(o.task_ids.size()) * o.episodes_per_task, progress_);
    sim::ExpertSettings expert_settings;
    expert_settings.noise = c_.pretrain.noise;
    eval::collect_to_store_sharded(sync_.group().get(), corpus, o, sim::expert_factory(expert_settings), 0, &bar);
    bar.finish();
  }
  // Not data-parallel (nn::VisualFeatureEncoder trains in one process): rank 0 trains it, the
  // others wait for the file.
  sync_.on_root("training the visual encoder", [&] { train_feature_encoder_on(corpus, model, summary_path); });
}

void Runner::train_feature_encoder_on(const std::string& corpus, const std::string& model,
                                      const std::string& summary_path) {
  nn::VisualFeatureConfig config = c_.features.encoder;
  config.threads = c_.run.threads;
  nn::VisualFeatureTrainSummary s;
  nn::VisualFeatureEncoder::train({corpus}, config, progress_, &s).save(model);
  json j = {{"frames", s.frames},         {"image_size", s.image_size}, {"feature_dim", config.feature_dim},
            {"first_loss", s.first_loss}, {"final_loss", s.final_loss}, {"held_out_loss", s.held_out_loss},
            {"seconds", s.seconds}};
  write_text_file_atomically(summary_path, j.dump(2) + "\n");
  log().info("visual encoder: {} frames, reconstruction MSE {:.5f} -> {:.5f} (held-out {:.5f}), {:.0f} s", s.frames,
             s.first_loss, s.final_loss, s.held_out_loss, s.seconds);
}

// The pretrained base policy, once per run folder (see pretrain.h): every seed's round 0
// fine-tunes the same checkpoint, as every method of the paper starts from one pi0.5.
void Runner::pretrain() {
  if (!c_.pretrain.enabled) return;
  const std::string dir = pretrain_dir(run_);
  fs::create_directories(dir);
  PretrainPaths paths{pretrain_corpus_path(run_), pretrain_policy_path(run_), pretrain_summary_path(run_)};
  if (done(paths.policy) && done(paths.summary)) return;
  PretrainResult r = pretrain_policy(c_, paths, progress_, sync_);
  log().info("pretraining: {} episodes ({} successes), loss {:.4f}, {:.0f} s + {:.0f} s", r.episodes, r.successes,
             r.final_loss, r.collect_s, r.train_s);
}

void Runner::round0(int64_t seed) {
  const std::string dir = shared_round0_dir(run_, seed);
  fs::create_directories(dir);
  const std::string demos = join(dir, "demos.h5"), valid = join(dir, "valid.h5");
  const std::string policy = round_file(dir, kPolicyFile);
  const std::string eval_path = round_file(dir, kEvalFile), eval_rollouts = round_file(dir, kEvalRolloutsFile);
  if (!done(demos)) {
    log().info("seed {} round 0: {} noisy-expert demos per task", seed, c_.sim.demos_per_task);
    collect_to(demos, collect_options(c_.sim.demos_per_task, 0, step_seed(seed, 0, 1)), expert(c_.sim.demo_noise), 0,
               "demos");
  }
  if (!done(valid)) {
    collect_to(valid, collect_options(c_.sim.valid_demos_per_task, LoopConfig::kValidFirstState, step_seed(seed, 0, 2)),
               expert(c_.sim.valid_noise), 0, "validation");
  }
  if (!done(policy)) {
    // The paper's SFT row: the pretrained policy fine-tuned on the demonstrations.
    const std::string init = c_.pretrain.enabled ? pretrain_policy_path(run_) : "";
    log().info("seed {} round 0: SFT policy on the demonstrations{}", seed, init.empty() ? "" : " from " + init);
    distill(demos, "", init, policy_config(PolicyObjective::kSft, seed, 0), policy);
  }
  // The round-0 evaluation episodes are kept: they join the critics' validation set.
  if (!done(eval_path)) evaluate_policy(policy, eval_path, "sft", seed, 0, eval_rollouts, Record::kCriticFrames);
  if (films(seed, 0)) sync_.on_root("filming sft", [&] { film_evaluation("sft", dir, eval_rollouts, ""); });
}

// Videos of one success and one failure per task of an evaluation (its kept episodes),
// replayed and filmed; the index is written last, so a killed run films again on resume.
void Runner::film_evaluation(const std::string& label, const std::string& round_dir, const std::string& episodes,
                             const std::string& critic_path) {
  const std::string index = videos_index_path(round_dir);
  if (fs::exists(index)) return;  // on the writing rank only (RankSync::on_root)
  sim::VideoSettings settings;
  settings.dir = videos_dir(round_dir);
  settings.which = sim::VideoSelection::kOutcomes;
  settings.render.frame_size = c_.eval.video_size;
  if (!critic_path.empty()) {
    auto curve = eval::critic_cost_curve(std::make_shared<const Critic>(Critic::load(critic_path)), critic_path);
    if (c_.critic_reads_features()) {
      // The filmed evaluation was recorded without cameras (Record::kActions): the critic's
      // features of the few filmed episodes come from their pictures rendered on a replay,
      // the ones a recording would have stored (sim/replay.h).
      settings.curve = [this, curve](const Episode& episode) {
        if (episode.float_obs.count(kObsFeatures)) return curve(episode);
        const nn::VisualFeatureEncoder& features = encoder();
        const std::string key = features.config().image_key;
        sim::EnvOptions cameras;
        cameras.agentview_rgb = key == kObsAgentviewRgb;
        cameras.eye_in_hand_rgb = key == kObsEyeInHandRgb;
        cameras.image_size = static_cast<int>(features.image_size());
        Episode with = episode;
        with.float_obs[kObsFeatures] =
            features.encode(sim::replay_camera_observations(episode, cameras).at(key), {"", episode.info.name, "obs/" + key});
        return curve(with);
      };
    } else {
      settings.curve = curve;
    }
  }
  sim::RolloutFilmer filmer(settings);
  EpisodeReader reader(episodes);
  for (const auto& info : reader.episodes()) filmer.offer(reader.read(info.name));
  const auto start = std::chrono::steady_clock::now();
  json list = json::array();
  for (const sim::RolloutVideo& v : filmer.write()) {
    // Names relative to the round folder: the run folder can move.
    list.push_back({{"video", fs::relative(v.video, round_dir).string()},
                    {"contact_sheet", v.contact_sheet.empty() ? "" : fs::relative(v.contact_sheet, round_dir).string()},
                    {"episode", v.episode},
                    {"task_id", v.task_id},
                    {"task_name", v.task_name},
                    {"success", v.success},
                    {"frames", v.frames},
                    {"critic", !critic_path.empty()}});
  }
  write_text_file_atomically(index, json{{"videos", list}}.dump(2) + "\n");
  log().info("{}: {} videos in {:.1f} s ({})", label, list.size(),
             std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), index);
}

// 1. Delta_R: the incoming policy on this round's training initial states. Round 1's incoming
// policy is the shared round-0 one and its seed does not name the method, so Delta_1 is the
// same for every method: collected once per seed (shared_delta1_path) and copied.
void Runner::collect_rollouts(const MethodSpec& method, int64_t seed, int round, const RoundPaths& p) {
  if (done(p.rollouts)) return;
  const std::string target = round == 1 ? shared_delta1_path(run_, seed) : p.rollouts;
  if (!done(target)) {
    auto incoming = std::make_shared<const Policy>(Policy::load(p.incoming_policy));
    const GuidanceRule rule = guidance_for(incoming->config().objective, incoming->config().guidance);
    log().info("{} seed {} round {}: collecting Delta_R", method.name, seed, round);
    collect_to(target,
               collect_options(c_.sim.rollouts_per_task, c_.rollout_first_state(round), step_seed(seed, round, 3)),
               eval::make_policy_action_source_factory(incoming, rule, p.incoming_policy), round,
               "rollouts " + method.name);
  }
  if (target != p.rollouts) sync_.on_root("copying " + target, [&] { copy_file_atomically(target, p.rollouts); });
}

// 2. The distillation's training set from the buffer D_R = demos + Delta_1..Delta_R.
void Runner::build_training_set(const MethodSpec& method, const std::vector<std::string>& buffer,
                                const RoundPaths& p) {
  if (done(p.train)) return;
  sync_.on_root("building " + p.train, [&] { write_training_set(method, buffer, p); });
}

void Runner::write_training_set(const MethodSpec& method, const std::vector<std::string>& buffer,
                                const RoundPaths& p) {
  const bool successes_only = method.training_set != TrainingSet::kLatestRound;
  Dataset out = load_dataset(buffer.front());
  out.info.masks.clear();
  const size_t first = method.training_set == TrainingSet::kSuccessfulSoFar ? 1 : buffer.size() - 1;
  for (size_t i = first; i < buffer.size(); ++i) {
    Dataset d = load_dataset(buffer[i]);
    for (auto& e : d.episodes) {
      if (successes_only && !e.info.success) continue;
      out.episodes.push_back(std::move(e));
    }
  }
  save_dataset(p.train, out);
}

// 3. The method's critic on D_R, its metrics on the shared validation set, and 4. the credit
// labels of the training set.
void Runner::train_critic(const MethodSpec& method, int64_t seed, int round, const std::vector<std::string>& buffer,
                          const RoundPaths& p) {
  if (!done(p.critic)) {
    const CriticConfig cc = critic_config(method, seed, round);
    log().info("{} seed {} round {}: critic ({}) on {} stores", method.name, seed, round, variant_name(cc.variant),
               buffer.size());
    const Critic critic = Critic::train_files(buffer, cc, progress_, sync_.group().get());
    sync_.on_root("saving " + p.critic, [&] { critic.save(p.critic); });
  }
  if (cross_fits(method) && !done(p.cross_fit)) {
    log().info("{} seed {} round {}: {} cross-fitted critics for the labels", method.name, seed, round,
               c_.credit.cross_fit);
    const CrossFit fit = train_cross_fitted(buffer, p.train, critic_config(method, seed, round), c_.credit.cross_fit, join(p.dir, "critic"),
                                            progress_, sync_.group().get());
    sync_.on_root("saving " + p.cross_fit, [&] { fit.write(p.cross_fit); });
  }
  if (!done(p.critic_metrics)) critic_metrics(p.critic, seed, p.critic_metrics, p.curves);
  if (!done(p.labels)) label(method, p);
}

// 4b. `pace credit eval` on this round: the critic's credit on Delta_R against Monte-Carlo
// values of the policy that collected it (the incoming one). Labels are recomputed on
// Delta_R alone (task-wise quantiles over the rollouts), as `pace credit eval` does without
// --labels: the loop's labels.h5 covers demos + Delta_R.
void Runner::evaluate_credit(const MethodSpec& method, int64_t seed, int round, const RoundPaths& p) {
  if (!c_.credit_eval.checks(method.name) || !method.critic || done(p.credit_eval)) return;
  eval::CreditEvalOptions o;
  o.frames_per_episode = c_.credit_eval.frames_per_episode;
  o.rollouts = c_.credit_eval.rollouts;
  o.seed = step_seed(seed, round, 17);
  o.num_threads = static_cast<size_t>(c_.run.collect_threads);
  o.credit = c_.credit;
  log().info("{} seed {} round {}: credit eval (K {}, N {})", method.name, seed, round, o.frames_per_episode,
             o.rollouts);
  // Not sharded: rank 0 rolls the continuations out, the others wait for its file.
  sync_.on_root("the credit evaluation", [&] {
    const std::string cross_fit = cross_fits(method) ? p.cross_fit : "";
    eval::CreditEvalResult r =
        eval::evaluate_credit_files({p.critic, p.incoming_policy, p.rollouts, "", cross_fit}, o, progress_);
    write_text_file_atomically(p.credit_eval, r.to_json() + "\n");
  });
}

// 5. The objective: the method's own, or the router's choice from the incoming success rate.
PolicyObjective Runner::choose_objective(const MethodSpec& method, int64_t seed, int round, const RoundPaths& p) {
  if (!method.uses_router()) return method.objective;
  if (!done(p.router)) {
    sync_.on_root("the router", [&] {
      RouterDecision d = route_objective(task_success_rates(p.rollouts), c_.router, round);
      write_text_file_atomically(p.router, d.to_json() + "\n");
      log().info("{} seed {} round {}: router {}", method.name, seed, round, d.reason);
    });
  }
  try {
    return RouterDecision::from_json(read_text_file(p.router)).choice;
  } catch (const Error& e) {
    // from_json knows the text, not the file it came from: named here.
    throw Error(e.message(), {p.router, "", ""});
  }
}

// Curriculum ablation (paper Table 3): both objectives from the same incoming checkpoint,
// Delta_R, labels and update budget; the loop goes on with the router's choice.
void Runner::curriculum_ablation(const MethodSpec& method, int64_t seed, int round, PolicyObjective chosen,
                                 const RoundPaths& p) {
  for (PolicyObjective alt : {PolicyObjective::kPrcfg, PolicyObjective::kFacd}) {
    const std::string adir = curriculum_dir(p.dir, objective_name(alt));
    fs::create_directories(adir);
    const std::string ap = round_file(adir, kPolicyFile), ae = round_file(adir, kEvalFile);
    if (alt == chosen) {
      // The router's choice is the loop's own policy: same inputs, same result.
      if (!done(ae)) sync_.on_root("copying " + p.eval, [&] { write_text_file_atomically(ae, read_text_file(p.eval)); });
      continue;
    }
    if (!done(ap)) distill(p.train, p.labels, p.incoming_policy, policy_config(alt, seed, round), ap);
    if (!done(ae)) evaluate_policy(ap, ae, method.name + "/" + objective_name(alt), seed, round, "", Record::kNone);
  }
}

void Runner::run_method_seed(const MethodSpec& method, int64_t seed) {
  if (method.round0_only) return;  // its evaluation is the shared round 0's
  std::vector<std::string> buffer = {join(shared_round0_dir(run_, seed), "demos.h5")};  // D_R
  for (int round = 1; round <= c_.run.rounds; ++round) {
    const RoundPaths p(run_, method.name, seed, round);
    fs::create_directories(p.dir);
    collect_rollouts(method, seed, round, p);
    buffer.push_back(p.rollouts);
    build_training_set(method, buffer, p);
    if (method.critic) train_critic(method, seed, round, buffer, p);
    evaluate_credit(method, seed, round, p);
    const PolicyObjective objective = choose_objective(method, seed, round, p);
    // 6. Distillation from the incoming checkpoint; 7. evaluation on the fixed states.
    if (!done(p.policy)) {
      log().info("{} seed {} round {}: distilling ({})", method.name, seed, round, objective_name(objective));
      distill(p.train, objective_needs_labels(objective) ? p.labels : "", p.incoming_policy,
              policy_config(objective, seed, round), p.policy);
    }
    // [eval] every_round = false: the intermediate rounds are not evaluated, unless the
    // curriculum ablation compares both objectives at this round.
    const bool ablates_curriculum = c_.run.curriculum_ablation && method.curriculum_ablated;
    if (!c_.eval.every_round && round < c_.run.rounds && !ablates_curriculum) continue;
    // The filmed round keeps its evaluation episodes: the videos replay them.
    const bool film = films(seed, round);
    if (!done(p.eval)) {
      evaluate_policy(p.policy, p.eval, method.name, seed, round, p.eval_rollouts, film ? Record::kActions : Record::kNone);
    }
    if (film) {
      sync_.on_root("filming " + method.name,
                    [&] { film_evaluation(method.name, p.dir, p.eval_rollouts, method.critic ? p.critic : ""); });
    }
    if (ablates_curriculum) curriculum_ablation(method, seed, round, objective, p);
  }
}

}  // namespace

eval::RolloutEvalOptions loop_evaluation_options(const LoopConfig& config, int64_t first_state, int64_t per_task,
                                                 uint64_t seed) {
  eval::RolloutEvalOptions o;
  o.task_ids = config.sim.task_ids;
  o.trials_per_task = per_task;
  o.first_init_state = first_state;
  o.seed = seed;
  // As the loop's environments (Runner's env_), with only the cameras the policy reads.
  o.env.state = true;
  if (config.render_agentview() || config.render_eye_in_hand())
    o.env.image_size = static_cast<int>(config.observations.image_size);
  o.env.agentview_rgb = config.policy_reads(kObsAgentviewRgb);
  o.env.eye_in_hand_rgb = config.policy_reads(kObsEyeInHandRgb);
  o.num_threads = static_cast<size_t>(config.run.collect_threads);
  return o;
}

eval::EvalResult evaluate_policy_file(const std::string& policy_path, const eval::RolloutEvalOptions& options,
                                      const std::string& label, bool progress) {
  auto policy = std::make_shared<const Policy>(Policy::load(policy_path));
  const GuidanceRule rule = guidance_for(policy->config().objective, policy->config().guidance);
  ProgressBar bar(label, static_cast<int64_t>(options.task_ids.size()) * options.trials_per_task, progress);
  eval::EvalResult r =
      eval::evaluate_rollouts(options, eval::make_policy_action_source_factory(policy, rule, policy_path), &bar);
  bar.finish();
  r.objective = objective_name(policy->config().objective);
  r.guidance = guidance_name(rule.kind);
  return r;
}

namespace {

// A file of `from`'s shared folder under the same name in `to`'s, unless it is there: a hard
// link under a temporary name renamed into place (a copy where the filesystem has no links).
void link_shared_file(const std::string& from, const std::string& to) {
  if (fs::exists(to) || !fs::exists(from)) return;
  fs::create_directories(fs::path(to).parent_path());
  AtomicFile out(to);
  std::error_code error;
  fs::create_hard_link(from, out.temp_path(), error);
  if (error) fs::copy_file(from, out.temp_path(), fs::copy_options::overwrite_existing, error);
  if (error) throw Error("cannot link or copy " + from + ": " + error.message(), {to, "", ""});
  out.commit();
}

// The ranks must run one loop: the same config text, methods, folder and --resume on each.
std::string loop_options_text(const LoopOptions& options, const std::string& hash,
                              const std::vector<std::string>& methods) {
  std::string mine = "config " + hash + ", --out " + options.out_dir + ", methods";
  for (const auto& m : methods) mine += " " + m;
  return mine + (options.resume ? ", --resume" : "");
}

}  // namespace

void run_loop(const LoopOptions& options) {
  const std::string text = read_text_file(options.config_path);
  LoopConfig config = LoopConfig::from_string(text, options.config_path);
  if (options.seeds) config.run.seeds = *options.seeds;
  if (!options.videos) config.eval.videos = false;
  std::vector<std::string> methods = options.methods.empty() ? config.run.methods : options.methods;
  for (const auto& m : methods) check_method(m, "--methods");
  if (options.out_dir.empty()) throw Error("an output folder is needed", {"", "", "--out"});

  const std::string hash = config_hash(text);
  const RankSync sync(options.group);
  sync.require_same_options(loop_options_text(options, hash, methods), "loop", options.config_path);
  bool resumed = false;  // the folder held a run before this start (read on the root rank)
  sync.on_root("preparing the run folder",
               [&] { resumed = prepare_run_folder(options.out_dir, text, hash, options.resume, "pace loop"); });
  if (!options.shared_from.empty()) {
    sync.on_root("linking the shared pretraining", [&] {
      for (auto path : {pretrain_policy_path, pretrain_summary_path, encoder_path, encoder_summary_path})
        link_shared_file(path(options.shared_from), path(options.out_dir));
    });
  }
  // Removed on return: a process that runs several folders (pace study) logs each to its own.
  const ScopedLogFile log_file(sync.writes() ? join(options.out_dir, "pace.log") : "");
  set_torch_threads(config.run.threads);
  log().info("pace loop: {} -> {} (methods {}, {} tasks, {} rounds, {} seeds, config {}){}{}", options.config_path,
             options.out_dir, methods.size(), config.sim.task_ids.size(), config.run.rounds, config.run.seeds.size(),
             hash, options.resume ? ", resuming" : "",
             options.group ? ", " + std::to_string(options.group->world_size()) + " ranks" : "");
  // The kernels decide the rounding, so the figures a seed gives (nn/compute_kernels.h).
  const ComputeKernels kernels = compute_kernels();
  log().info("computing on {}", describe(kernels));
  sync.on_root("recording the machine", [&] {
    if (add_to_machine_record(options.out_dir, kernels, resumed)) {
      log().warn("this run folder was last started on other CPU kernels ({}): rounds computed from now on round "
                 "differently from an uninterrupted run's",
                 machine_record_path(options.out_dir));
    }
  });
  const auto start = std::chrono::steady_clock::now();
  Runner runner(config, options.out_dir, options.progress, sync);
  runner.pretrain();
  runner.train_feature_encoder();
  for (int64_t seed : config.run.seeds) {
    runner.round0(seed);
    for (const auto& m : methods) runner.run_method_seed(method_spec(m), seed);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  // The methods run, for `pace report`.
  json done = {{"methods", methods}, {"seconds", seconds}};
  sync.on_root("finishing the run folder",
               [&] { write_text_file_atomically(join(options.out_dir, "loop_done.json"), done.dump(2) + "\n"); });
  log().info("pace loop finished in {}", format_duration(seconds));
}

}  // namespace pace::loop

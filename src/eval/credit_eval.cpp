#include "eval/credit_eval.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/error.h"
#include "core/progress.h"
#include "core/rng.h"
#include "critic/critic.h"
#include "credit/phase_progress_credit.h"
#include "critic/critic_metrics.h"
#include "eval/policy_action_source.h"
#include "policy/policy.h"
#include "sim/continuation.h"
#include "sim/tasks/tasks.h"
#include "targets/remaining_cost.h"

namespace pace::eval {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

nlohmann::json number_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }

// sum_{i<k} gamma^i: the survival cost of k steps (c = 1 per step, eq (2)).
double survival_cost(int64_t k, double gamma) {
  double sum = 0.0, g = 1.0;
  for (int64_t i = 0; i < k; ++i, g *= gamma) sum += g;
  return sum;
}

// One continuation's remaining cost from the restored frame, eq (2) with the episode ending
// `steps` later: sum_{k<m} gamma^k + gamma^m c_term, c_term from eq (1).
double continuation_return(int64_t steps, bool success, double gamma, double c_fail) {
  return survival_cost(steps, gamma) + std::pow(gamma, static_cast<double>(steps)) * terminal_cost(success, c_fail);
}

// eq (10) at frame t from any per-frame value column known at t and t + k:
// s_t = C_t - [sum_{i<k} gamma^i + gamma^k B], k = min(H, T - t), B = C_{t+k}, or the recorded
// terminal cost when the window reaches the end (as credit_scores does).
double credit_at(double value_t, double value_t_plus_k, int64_t t, int64_t length, bool success, double c_fail,
                 double gamma, int horizon) {
  const int64_t k = std::min<int64_t>(horizon, length - t);
  const double boot = t + k < length ? value_t_plus_k : terminal_cost(success, c_fail);
  return value_t - (survival_cost(k, gamma) + std::pow(gamma, static_cast<double>(k)) * boot);
}

uint64_t continuation_seed(uint64_t seed, int64_t task_id, size_t episode, int64_t frame, int64_t n) {
  uint64_t h = Rng::mix(seed ^ 0x43524544ULL);  // "CRED"
  for (uint64_t v : {static_cast<uint64_t>(task_id), static_cast<uint64_t>(episode), static_cast<uint64_t>(frame),
                     static_cast<uint64_t>(n)}) {
    h = Rng::mix(h ^ v);
  }
  return h >> 1;  // below 2^63, like sim::episode_seed
}

// What one episode contributes, kept after its observations are dropped.
struct EpisodeWork {
  EpisodeInfo info;
  size_t index = 0;        // in the store
  NdArray<float> actions;  // [T, 7], replayed to restore frames
  std::vector<int16_t> phase;
  std::vector<double> cost_hat, cost_raw, target, credit;
  std::vector<int64_t> anchors;                               // K frames
  std::vector<int64_t> value_frames;                          // anchors and their t + H inside the episode, ascending
  std::vector<std::vector<float>> expected_state;             // per value frame, [kStateSize] or empty
  std::map<int64_t, double> value, value_std, value_success;  // by value frame
};

void check_restorable(const EpisodeInfo& info, const std::string& file) {
  const ErrorContext where{file, info.name, ""};
  if (info.task_id < 0 || info.task_id >= sim::task_count()) {
    throw Error("task_id " + std::to_string(info.task_id) + " is not a task of the embedded benchmark (0.." +
                    std::to_string(sim::task_count() - 1) + "): its frames cannot be restored",
                {file, info.name, "task_id"});
  }
  auto task = sim::make_task(info.task_id);
  if (!info.task_name.empty() && info.task_name != task->name()) {
    throw Error("task '" + info.task_name + "' is not benchmark task " + std::to_string(info.task_id) + " ('" +
                    task->name() + "'): its frames cannot be restored",
                {file, info.name, "task_name"});
  }
  if (info.init_state < 0) {
    throw Error(
        "no init_state: frames are restored by replaying the actions from the benchmark's initial state, which "
        "this store does not record (an imported LIBERO / robomimic file?); collect with `pace sim collect`",
        {file, info.name, "init_state"});
  }
  if (info.step_limit > 0 && info.step_limit != task->step_limit()) {
    throw Error("step limit " + std::to_string(info.step_limit) + " differs from the task's " +
                    std::to_string(task->step_limit()),
                {file, info.name, "step_limit"});
  }
  if (info.num_samples <= 0) throw Error("the episode has no frames", where);
  if (info.num_samples > task->step_limit()) {
    throw Error(
        std::to_string(info.num_samples) + " frames exceed the task's step limit " + std::to_string(task->step_limit()),
        {file, info.name, "num_samples"});
  }
}

struct Pool {
  std::set<std::string> episodes;
  std::vector<double> hat, raw, realised, value, credit_critic, credit_mc;
  int64_t positives = 0, positives_agree = 0, negatives = 0, negatives_agree = 0;

  void add(const CreditEvalFrame& f) {
    episodes.insert(f.episode);
    hat.push_back(f.cost_hat);
    raw.push_back(f.cost_raw);
    realised.push_back(f.realised);
    value.push_back(f.value_mc);
    credit_critic.push_back(f.credit_critic);
    credit_mc.push_back(f.credit_mc);
    const auto pos = static_cast<int16_t>(Condition::kPositive), neg = static_cast<int16_t>(Condition::kNegative);
    if (f.label == pos) {
      ++positives;
      positives_agree += f.label_mc == pos ? 1 : 0;
    }
    if (f.label == neg) {
      ++negatives;
      negatives_agree += f.label_mc == neg ? 1 : 0;
    }
  }

  CreditEvalGroup group(int64_t task_id, const std::string& task_name) const {
    auto mae = [](const std::vector<double>& a, const std::vector<double>& b) {
      if (a.empty()) return kNaN;
      double sum = 0.0;
      for (size_t i = 0; i < a.size(); ++i) sum += std::abs(a[i] - b[i]);
      return sum / static_cast<double>(a.size());
    };
    auto ratio = [](int64_t a, int64_t b) { return b > 0 ? static_cast<double>(a) / static_cast<double>(b) : kNaN; };
    CreditEvalGroup g;
    g.task_id = task_id;
    g.task_name = task_name;
    g.episodes = static_cast<int64_t>(episodes.size());
    g.frames = static_cast<int64_t>(hat.size());
    g.mae_hat_mc = mae(hat, value);
    g.mae_raw_mc = mae(raw, value);
    g.mae_hat_realised = mae(hat, realised);
    g.mae_raw_realised = mae(raw, realised);
    g.mae_realised_mc = mae(realised, value);
    g.credit_spearman = spearman_correlation(credit_critic, credit_mc);
    g.positives = positives;
    g.positives_agree = positives_agree;
    g.positive_precision = ratio(positives_agree, positives);
    g.negatives = negatives;
    g.negatives_agree = negatives_agree;
    g.negative_precision = ratio(negatives_agree, negatives);
    return g;
  }
};

nlohmann::json group_json(const CreditEvalGroup& g) {
  return {{"task_id", g.task_id},
          {"task_name", g.task_name},
          {"episodes", g.episodes},
          {"frames", g.frames},
          {"mae_hat_mc", number_or_null(g.mae_hat_mc)},
          {"mae_raw_mc", number_or_null(g.mae_raw_mc)},
          {"mae_hat_realised", number_or_null(g.mae_hat_realised)},
          {"mae_raw_realised", number_or_null(g.mae_raw_realised)},
          {"mae_realised_mc", number_or_null(g.mae_realised_mc)},
          {"credit_spearman", number_or_null(g.credit_spearman)},
          {"positives", g.positives},
          {"positives_agree", g.positives_agree},
          {"positive_precision", number_or_null(g.positive_precision)},
          {"negatives", g.negatives},
          {"negatives_agree", g.negatives_agree},
          {"negative_precision", number_or_null(g.negative_precision)}};
}

}  // namespace

void validate_credit_eval_options(const CreditEvalOptions& options) {
  if (options.rollouts < 1) {
    throw Error("--rollouts must be at least 1, got " + std::to_string(options.rollouts), {"", "", "--rollouts"});
  }
  if (options.frames_per_episode < 0) {
    throw Error(
        "--frames-per-episode must be >= 0 (0: two per phase), got " + std::to_string(options.frames_per_episode),
        {"", "", "--frames-per-episode"});
  }
  if (options.num_envs < 1) throw Error("--envs must be at least 1", {"", "", "--envs"});
  validate_credit_config(options.credit);
}

std::vector<int64_t> credit_eval_frames(const std::vector<int16_t>& phase, int64_t k) {
  const int64_t T = static_cast<int64_t>(phase.size());
  std::vector<int64_t> frames;
  if (T == 0 || k <= 0) return frames;
  if (k >= T) {
    for (int64_t t = 0; t < T; ++t) frames.push_back(t);
    return frames;
  }
  std::vector<int64_t> boundaries;
  for (int64_t t = 1; t < T; ++t) {
    if (phase[static_cast<size_t>(t)] != phase[static_cast<size_t>(t - 1)]) boundaries.push_back(t);
  }
  std::set<int64_t> chosen;
  const int64_t nb = static_cast<int64_t>(boundaries.size());
  if (nb >= k) {
    // k evenly spread boundaries, the first and the last included.
    for (int64_t i = 0; i < k; ++i) {
      const int64_t j = k == 1 ? 0 : (i * (nb - 1) + (k - 1) / 2) / (k - 1);
      chosen.insert(boundaries[static_cast<size_t>(j)]);
    }
  } else {
    chosen.insert(boundaries.begin(), boundaries.end());
  }
  // Fill with evenly spaced frames (centres of k equal slices), each moved to the nearest free one.
  for (int64_t i = 0; static_cast<int64_t>(chosen.size()) < k && i < k; ++i) {
    const int64_t centre = std::min<int64_t>(T - 1, (2 * i + 1) * T / (2 * k));
    for (int64_t d = 0; d < T; ++d) {
      if (centre - d >= 0 && !chosen.count(centre - d)) {
        chosen.insert(centre - d);
        break;
      }
      if (centre + d < T && !chosen.count(centre + d)) {
        chosen.insert(centre + d);
        break;
      }
    }
  }
  for (int64_t t = 0; static_cast<int64_t>(chosen.size()) < k && t < T; ++t) chosen.insert(t);
  return {chosen.begin(), chosen.end()};
}

CreditEvalResult evaluate_credit(const EpisodeReader& data, const CreditEvalSources& sources,
                                 const CreditEvalOptions& options, bool progress_bar) {
  validate_credit_eval_options(options);
  if (!sources.costs) throw Error("credit eval needs per-frame costs (a critic)");
  if (!sources.cost_model) throw Error("credit eval needs the cost model (gamma, C_fail)");
  if (!sources.policy) throw Error("credit eval needs an action source for the continuations");
  const std::string& file = data.path();
  const RemainingCostModel& costs = *sources.cost_model;
  const double gamma = costs.gamma();
  const int horizon = options.credit.horizon;
  if (data.episodes().empty()) throw Error("the store has no episodes", {file, "", ""});
  // Every episode is checked before the first one is read: one clear line, nothing run.
  for (const EpisodeInfo& info : data.episodes()) {
    check_restorable(info, file);
    costs.c_fail(info.task_id);
    if (sources.labels) {
      auto it = sources.labels->episodes.find(info.name);
      if (it == sources.labels->episodes.end() || !it->second.ints.count("condition")) {
        throw Error("the labels have no `condition` for this demo", {sources.labels_source, info.name, "condition"});
      }
    }
  }

  ReadOptions read = sources.read;
  if (!read.only_obs_keys.empty()) read.only_obs_keys.insert(kObsState);  // for the bitwise replay check
  std::vector<EpisodeWork> work;
  std::vector<EpisodeCredit> credits;
  for (const EpisodeInfo& info : data.episodes()) {
    Episode e = data.read(info.name, read);
    const int64_t T = e.length();
    const ErrorContext where{file, info.name, ""};
    if (e.actions.rows() != T || e.actions.row_size() != sim::kActionSize) {
      throw Error("actions must be [T, " + std::to_string(sim::kActionSize) + "] to replay",
                  {file, info.name, "actions"});
    }
    EpisodeWork w;
    w.info = e.info;
    w.index = work.size();
    w.phase = e.phase;
    if (static_cast<int64_t>(w.phase.size()) != T) w.phase.assign(static_cast<size_t>(T), -1);
    FrameCosts c = sources.costs(e);
    if (static_cast<int64_t>(c.cost_hat.size()) != T || static_cast<int64_t>(c.cost_raw.size()) != T) {
      throw Error(
          "the critic returned " + std::to_string(c.cost_hat.size()) + " costs for " + std::to_string(T) + " frames",
          where);
    }
    w.cost_hat = std::move(c.cost_hat);
    w.cost_raw = std::move(c.cost_raw);
    w.target = costs.targets(e.info);  // eq (2) of the recorded episode: the realised return
    const double c_fail = costs.c_fail(e.info.task_id);
    // eq (10) from the critic's C_hat (or the cost its source names) over the whole episode.
    if (!c.credit_cost.empty() && static_cast<int64_t>(c.credit_cost.size()) != T) {
      throw Error("the critic returned " + std::to_string(c.credit_cost.size()) + " credit costs for " +
                      std::to_string(T) + " frames",
                  where);
    }
    w.credit = credit_scores(c.credit_cost.empty() ? w.cost_hat : c.credit_cost, e.info.success, c_fail, gamma,
                             horizon);
    const int64_t k = options.frames_per_episode > 0
                          ? options.frames_per_episode
                          : 2 * std::max<int64_t>(1, sim::make_task(info.task_id)->num_phases());
    w.anchors = credit_eval_frames(w.phase, k);
    std::set<int64_t> value_frames(w.anchors.begin(), w.anchors.end());
    for (int64_t t : w.anchors) {
      if (t + horizon < T) value_frames.insert(t + horizon);  // V_{t+H} bootstraps the V credit
    }
    w.value_frames.assign(value_frames.begin(), value_frames.end());
    auto state = e.float_obs.find(kObsState);
    const bool has_state = state != e.float_obs.end() && state->second.row_size() == sim::kStateSize;
    for (int64_t t : w.value_frames) {
      if (has_state) {
        const float* row = state->second.row(t);
        w.expected_state.emplace_back(row, row + sim::kStateSize);
      } else {
        w.expected_state.emplace_back();
      }
    }
    w.actions = std::move(e.actions);
    credits.push_back({info.name, e.info, w.credit});
    work.push_back(std::move(w));
  }

  // The labels under test: the given file's, or the method's own rule over every frame.
  CreditLabels recomputed;
  if (!sources.labels) recomputed = assign_conditions(credits, options.credit);
  auto condition_of = [&](const EpisodeWork& w) -> const std::vector<int16_t>& {
    if (sources.labels) return sources.labels->episodes.at(w.info.name).ints.at("condition");
    return recomputed.condition.at(w.info.name);
  };

  CreditEvalResult result;
  result.options = options;
  result.gamma = gamma;
  result.labels_source = sources.labels ? sources.labels_source : "recomputed";
  std::map<int64_t, std::vector<EpisodeWork*>> by_task;
  for (EpisodeWork& w : work) {
    by_task[w.info.task_id].push_back(&w);
    result.value_frames += static_cast<int64_t>(w.value_frames.size());
  }
  result.continuations = result.value_frames * options.rollouts;

  sim::EnvOptions env = sources.env;
  env.state = true;  // the replay check compares obs/state; a policy reads only its own keys
  std::unique_ptr<ProgressBar> bar;
  if (progress_bar) bar = std::make_unique<ProgressBar>("credit eval", result.continuations);
  for (auto& [task_id, episodes] : by_task) {
    std::vector<sim::ContinuationStart> starts;
    for (EpisodeWork* w : episodes) {
      for (size_t v = 0; v < w->value_frames.size(); ++v) {
        const int64_t t = w->value_frames[v];
        const float* expected = w->expected_state[v].empty() ? nullptr : w->expected_state[v].data();
        for (int64_t n = 0; n < options.rollouts; ++n) {
          starts.push_back({w->info.init_state, w->actions.row(0), t,
                            continuation_seed(options.seed, task_id, w->index, t, n), expected, w->info.name});
          result.replayed_steps += t;
        }
      }
    }
    std::vector<sim::ContinuationOutcome> outcomes;
    try {
      outcomes = sim::run_continuations(task_id, env, starts, sources.policy, {options.num_envs, options.num_threads},
                                        bar.get());
    } catch (const Error& e) {
      throw Error(e.message(), {file, e.context().episode, e.context().key});
    }
    size_t next = 0;
    for (EpisodeWork* w : episodes) {
      const double c_fail = costs.c_fail(task_id);
      for (int64_t t : w->value_frames) {
        double sum = 0.0, sum_sq = 0.0, successes = 0.0;
        for (int64_t n = 0; n < options.rollouts; ++n, ++next) {
          const sim::ContinuationOutcome& o = outcomes[next];
          const double g = continuation_return(o.steps, o.success, gamma, c_fail);  // eq (2) from frame t
          sum += g;
          sum_sq += g * g;
          successes += o.success ? 1.0 : 0.0;
          result.control_steps += o.steps;
        }
        const double n = static_cast<double>(options.rollouts);
        const double mean = sum / n;  // the Monte-Carlo value V(t)
        w->value[t] = mean;
        w->value_std[t] = std::sqrt(std::max(0.0, sum_sq / n - mean * mean));
        w->value_success[t] = successes / n;
      }
    }
  }
  if (bar) bar->finish();

  // Anchor frames, then V-based labels per task: the top q_pos of the task's V credits are
  // positive, the bottom q_neg negative (the quantile rule of credit/, without protection:
  // the truth has no reason to favour demonstrations).
  for (EpisodeWork& w : work) {
    const double c_fail = costs.c_fail(w.info.task_id);
    const int64_t T = w.info.num_samples;
    const std::vector<int16_t>& condition = condition_of(w);
    if (static_cast<int64_t>(condition.size()) != T) {
      throw Error(
          "the labels have " + std::to_string(condition.size()) + " conditions for " + std::to_string(T) + " frames",
          {result.labels_source, w.info.name, "condition"});
    }
    for (int64_t t : w.anchors) {
      CreditEvalFrame f;
      f.episode = w.info.name;
      f.task_id = w.info.task_id;
      f.frame = t;
      f.length = T;
      f.success = w.info.success;
      f.phase = w.phase[static_cast<size_t>(t)];
      f.value_mc = w.value.at(t);
      f.value_mc_std = w.value_std.at(t);
      f.value_mc_success = w.value_success.at(t);
      f.realised = w.target[static_cast<size_t>(t)];
      f.cost_hat = w.cost_hat[static_cast<size_t>(t)];
      f.cost_raw = w.cost_raw[static_cast<size_t>(t)];
      f.credit_critic = w.credit[static_cast<size_t>(t)];
      const int64_t k = std::min<int64_t>(horizon, T - t);
      f.bootstrap_mc = t + k < T ? w.value.at(t + k) : terminal_cost(w.info.success, c_fail);
      // eq (10) with V in place of C_hat.
      f.credit_mc = credit_at(f.value_mc, f.bootstrap_mc, t, T, w.info.success, c_fail, gamma, horizon);
      f.label = condition[static_cast<size_t>(t)];
      result.frames.push_back(f);
    }
  }
  std::map<int64_t, std::vector<CreditEvalFrame*>> frames_by_task;
  for (CreditEvalFrame& f : result.frames) frames_by_task[f.task_id].push_back(&f);
  for (auto& [task_id, frames] : frames_by_task) {
    std::vector<double> s;
    for (const CreditEvalFrame* f : frames) s.push_back(f->credit_mc);
    const double tau_pos = linear_quantile(s, 1.0 - options.credit.q_pos);
    const double tau_neg = linear_quantile(s, options.credit.q_neg);
    for (CreditEvalFrame* f : frames) {
      f->label_mc = static_cast<int16_t>(f->credit_mc >= tau_pos   ? Condition::kPositive
                                         : f->credit_mc <= tau_neg ? Condition::kNegative
                                                                   : Condition::kNone);
    }
  }

  Pool all;
  std::map<int64_t, Pool> pools;
  for (const CreditEvalFrame& f : result.frames) {
    all.add(f);
    pools[f.task_id].add(f);
  }
  for (const auto& [task_id, pool] : pools)
    result.tasks.push_back(pool.group(task_id, sim::make_task(task_id)->name()));
  result.overall = all.group(-1, "all");
  return result;
}

CreditEvalResult evaluate_credit_files(const CreditEvalPaths& paths, const CreditEvalOptions& options,
                                       bool progress_bar) {
  validate_credit_eval_options(options);
  // Cheap checks first: the store and the labels, then the checkpoints.
  EpisodeReader reader(paths.data);
  for (const EpisodeInfo& info : reader.episodes()) check_restorable(info, paths.data);
  CreditEvalOptions opts = options;
  std::unique_ptr<LabelsFile> labels;
  if (!paths.labels.empty()) {
    labels = std::make_unique<LabelsFile>(read_labels(paths.labels));
    check_labels_match(*labels, paths.labels, reader);
    // The labels' own credit rule, so that V credit is computed like theirs.
    auto attr = [&](const char* key, double fallback) {
      auto it = labels->number_attrs.find(key);
      return it == labels->number_attrs.end() ? fallback : it->second;
    };
    opts.credit.horizon = static_cast<int>(attr("horizon", opts.credit.horizon));
    opts.credit.q_pos = attr("q_pos", opts.credit.q_pos);
    opts.credit.q_neg = attr("q_neg", opts.credit.q_neg);
    opts.credit.rho_fail = attr("rho_fail", opts.credit.rho_fail);
    const auto source = labels->string_attrs.find("credit_source");
    if (source != labels->string_attrs.end() && source->second != "privileged_progress") {
      opts.credit.source = parse_credit_source(source->second);
    }
    validate_credit_config(opts.credit);
  }
  auto critic = std::make_shared<const Critic>(Critic::load(paths.critic));
  critic->check_compatible(reader);
  auto policy = std::make_shared<const Policy>(Policy::load(paths.policy));
  CreditEvalSources sources;
  sources.env = env_options_from_text("auto", 0, policy.get());
  sources.env.state = true;
  check_policy_runs_on(*policy, sources.env, paths.policy);
  sources.policy = make_policy_action_source_factory(policy, policy->config().guidance, paths.policy);
  sources.cost_model = &critic->cost_model();
  const bool phase_progress = opts.credit.source == CreditSource::kPhaseProgress && critic->config().uses_phase() &&
                              critic->config().uses_progress();
  std::map<int64_t, double> typical;
  std::map<int64_t, int64_t> phases;
  if (phase_progress) {
    typical = typical_success_lengths(reader.episodes());
    for (const CriticTask& task : critic->tasks()) phases[task.task_id] = task.num_phases;
  } else {
    opts.credit.source = CreditSource::kCost;  // a critic without both heads: its C_hat credit, as labelling does
  }
  sources.costs = [critic, file = paths.data, phase_progress, typical, phases](const Episode& e) {
    CriticPrediction p = critic->predict({&e}, file).at(0);
    FrameCosts out{std::move(p.cost_hat), std::move(p.cost_raw), {}};
    if (phase_progress) {
      out.credit_cost = potential_cost(p.phase_pred, p.progress_pred, phases.at(e.info.task_id),
                                       typical.at(e.info.task_id), e.info.name, "progress_pred");
    }
    return out;
  };
  sources.read = critic->read_options();
  sources.labels = labels.get();
  if (labels) sources.labels_source = paths.labels;
  return evaluate_credit(reader, sources, opts, progress_bar);
}

std::string CreditEvalResult::to_json() const {
  nlohmann::json j;
  j["options"] = {{"frames_per_episode", options.frames_per_episode},
                  {"rollouts", options.rollouts},
                  {"seed", options.seed},
                  {"num_envs", options.num_envs},
                  {"horizon", options.credit.horizon},
                  {"q_pos", options.credit.q_pos},
                  {"q_neg", options.credit.q_neg},
                  {"rho_fail", options.credit.rho_fail},
                  {"source", credit_source_name(options.credit.source)},
                  {"demos_positive", options.credit.demos_positive}};
  j["gamma"] = gamma;
  j["labels_source"] = labels_source;
  j["value_frames"] = value_frames;
  j["continuations"] = continuations;
  j["control_steps"] = control_steps;
  j["replayed_steps"] = replayed_steps;
  j["overall"] = group_json(overall);
  nlohmann::json tasks_json = nlohmann::json::array();
  for (const CreditEvalGroup& g : tasks) tasks_json.push_back(group_json(g));
  j["tasks"] = std::move(tasks_json);
  nlohmann::json frames_json = nlohmann::json::array();
  for (const CreditEvalFrame& f : frames) {
    frames_json.push_back({{"episode", f.episode},
                           {"task_id", f.task_id},
                           {"frame", f.frame},
                           {"length", f.length},
                           {"success", f.success},
                           {"phase", f.phase},
                           {"value_mc", number_or_null(f.value_mc)},
                           {"value_mc_std", number_or_null(f.value_mc_std)},
                           {"value_mc_success", number_or_null(f.value_mc_success)},
                           {"realised", number_or_null(f.realised)},
                           {"cost_hat", number_or_null(f.cost_hat)},
                           {"cost_raw", number_or_null(f.cost_raw)},
                           {"credit_critic", number_or_null(f.credit_critic)},
                           {"credit_mc", number_or_null(f.credit_mc)},
                           {"bootstrap_mc", number_or_null(f.bootstrap_mc)},
                           {"label", f.label},
                           {"label_mc", f.label_mc}});
  }
  j["frames"] = std::move(frames_json);
  return j.dump();
}

std::string CreditEvalResult::to_text() const {
  std::ostringstream out;
  char line[400];
  auto num = [](double v, const char* format) {
    char buf[32] = "-";
    if (std::isfinite(v)) std::snprintf(buf, sizeof buf, format, v);
    return std::string(buf);
  };
  auto precision = [&](double p, int64_t agree, int64_t total) {
    return num(100.0 * p, "%.0f%%") + " (" + std::to_string(agree) + "/" + std::to_string(total) + ")";
  };
  std::snprintf(line, sizeof line,
                "%lld anchor frames, %lld value frames x %lld rollouts = %lld continuations (%lld steps run, %lld "
                "replayed); H %d, labels %s\n",
                static_cast<long long>(frames.size()), static_cast<long long>(value_frames),
                static_cast<long long>(options.rollouts), static_cast<long long>(continuations),
                static_cast<long long>(control_steps), static_cast<long long>(replayed_steps), options.credit.horizon,
                labels_source.c_str());
  out << line;
  std::snprintf(line, sizeof line, "%-34s %6s | %7s %7s | %7s %7s | %7s | %6s | %-13s %-13s\n", "", "frames", "hat-V",
                "raw-V", "hat-y", "raw-y", "y-V", "rho", "P(pos)", "P(neg)");
  out << line;
  auto row = [&](const CreditEvalGroup& g, const std::string& name) {
    std::snprintf(line, sizeof line, "%-34s %6lld | %7s %7s | %7s %7s | %7s | %6s | %-13s %-13s\n", name.c_str(),
                  static_cast<long long>(g.frames), num(g.mae_hat_mc, "%.2f").c_str(),
                  num(g.mae_raw_mc, "%.2f").c_str(), num(g.mae_hat_realised, "%.2f").c_str(),
                  num(g.mae_raw_realised, "%.2f").c_str(), num(g.mae_realised_mc, "%.2f").c_str(),
                  num(g.credit_spearman, "%.3f").c_str(),
                  precision(g.positive_precision, g.positives_agree, g.positives).c_str(),
                  precision(g.negative_precision, g.negatives_agree, g.negatives).c_str());
    out << line;
  };
  for (const CreditEvalGroup& g : tasks) {
    char name[64];
    std::snprintf(name, sizeof name, "task %2lld %s", static_cast<long long>(g.task_id), g.task_name.c_str());
    row(g, name);
  }
  row(overall, "overall");
  out << "MAE in return units against the Monte-Carlo value V and the realised return y; rho: Spearman of the\n"
         "critic's eq (10) credit with V's; P: precision of the labels against V-based labels.\n";
  return out.str();
}

}  // namespace pace::eval

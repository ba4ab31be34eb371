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

#include "core/enum_names.h"
#include "core/error.h"
#include "core/json_number.h"
#include "core/progress.h"
#include "core/rng.h"
#include "critic/critic.h"
#include "credit/cross_fitting.h"
#include "credit/phase_progress_credit.h"
#include "critic/critic_metrics.h"
#include "eval/policy_action_source.h"
#include "policy/policy.h"
#include "sim/episode_runner.h"
#include "sim/tasks/tasks.h"
#include "targets/remaining_cost.h"

namespace pace::eval {

namespace {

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
  std::map<int64_t, double> value_a, value_b;                 // the even and odd continuations' means
  std::vector<std::vector<double>> source_credit;             // leaderboard: per source of leaderboard_sources()
};

// The credit sources of the leaderboard, in its order.
struct LeaderboardSource {
  const char* name;
  const char* description;
  FailureEnd failure_end;
};
const std::vector<LeaderboardSource>& leaderboard_sources() {
  static const std::vector<LeaderboardSource> sources = {
      {"C_hat (terminal)", "eq (10) on the critic's C_hat, the paper's terminal bootstrap", FailureEnd::kTerminal},
      {"C_hat (truncated)", "eq (10) on C_hat, a time-out bootstrapped from its last frame", FailureEnd::kTruncated},
      {"C_hat (excluded)", "eq (10) on C_hat, a failure's last H frames without condition", FailureEnd::kExcluded},
      {"C_raw (terminal)", "eq (10) on the base critic's C_raw", FailureEnd::kTerminal},
      {"phase-progress heads", "eq (10) on the critic's phase-progress cost", FailureEnd::kTerminal},
      {"privileged progress", "eq (10) on the simulator's phase-progress cost (an upper bound)", FailureEnd::kTerminal},
      {"outcome only", "+1 on every frame of a success, -1 of a failure", FailureEnd::kTerminal},
      {"random", "uniform in [0, 1) per frame", FailureEnd::kTerminal},
  };
  return sources;
}

// Every source's credit over every frame of one episode (empty where the critic or the store
// does not offer its cost).
std::vector<std::vector<double>> source_credits(const FrameCosts& c, const EpisodeInfo& info, int64_t T, double c_fail,
                                                double gamma, const CreditEvalOptions& options, size_t index) {
  CreditConfig terminal = options.credit, truncated = options.credit;
  terminal.failure_end = FailureEnd::kTerminal;
  truncated.failure_end = FailureEnd::kTruncated;
  auto on = [&](const std::vector<double>& cost, const CreditConfig& config) {
    return cost.empty() ? std::vector<double>{} : episode_credit(cost, info.success, c_fail, gamma, config);
  };
  std::vector<std::vector<double>> out;
  out.push_back(on(c.cost_hat, terminal));
  out.push_back(on(c.cost_hat, truncated));
  out.push_back(on(c.cost_hat, terminal));  // excluded: terminal credit, the tail dropped by the labels
  out.push_back(on(c.cost_raw, terminal));
  out.push_back(on(c.cost_phase_progress, terminal));
  out.push_back(on(c.cost_privileged, terminal));
  out.emplace_back(static_cast<size_t>(T), info.success ? 1.0 : -1.0);
  Rng rng(Rng::mix(options.seed ^ Rng::mix(0x524E44ULL ^ index)));  // "RND"
  std::vector<double> random(static_cast<size_t>(T));
  for (double& v : random) v = rng.uniform();
  out.push_back(std::move(random));
  return out;
}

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

// One correlation with its 95% interval over resampled episodes and the MC credit's reliability.
struct Correlation {
  double rho = kNaN, lo = kNaN, hi = kNaN, reliability = kNaN;
  // The same within episodes: each episode's credits minus their episode mean (episodes with
  // one anchor left out), so that an outcome-level difference between episodes does not count.
  double within = kNaN, within_lo = kNaN, within_hi = kNaN, within_reliability = kNaN;
};

// Values minus their episode's mean, for the frames of episodes with at least two of them.
void within_episode(const std::vector<std::vector<size_t>>& frames_of, const std::vector<double>& a,
                    const std::vector<double>& b, const std::vector<size_t>& pick, std::vector<double>& out_a,
                    std::vector<double>& out_b) {
  for (size_t e : pick) {
    const std::vector<size_t>& f = frames_of[e];
    if (f.size() < 2) continue;
    double ma = 0.0, mb = 0.0;
    for (size_t i : f) {
      ma += a[i];
      mb += b[i];
    }
    ma /= static_cast<double>(f.size());
    mb /= static_cast<double>(f.size());
    for (size_t i : f) {
      out_a.push_back(a[i] - ma);
      out_b.push_back(b[i] - mb);
    }
  }
}

// Frames of one group with the episode each belongs to (the bootstrap's unit).
struct CorrelationPool {
  std::vector<size_t> episode;  // dense index per frame
  std::vector<double> critic, mc, mc_a, mc_b;
  std::map<std::string, size_t> index;

  void add(const CreditEvalFrame& f) {
    auto it = index.emplace(f.episode, index.size()).first;
    episode.push_back(it->second);
    critic.push_back(f.credit_critic);
    mc.push_back(f.credit_mc);
    mc_a.push_back(f.credit_mc_a);
    mc_b.push_back(f.credit_mc_b);
  }

  // Episodes are resampled with replacement (frames of one episode are not independent); the
  // interval is the 2.5 and 97.5 percentiles of the resampled Spearman coefficients.
  Correlation correlate(int64_t resamples, uint64_t seed) const {
    Correlation c;
    if (critic.empty()) return c;
    c.rho = spearman_correlation(critic, mc);
    c.reliability = split_half_reliability(mc_a, mc_b);
    std::vector<std::vector<size_t>> frames_of(index.size());
    for (size_t i = 0; i < episode.size(); ++i) frames_of[episode[i]].push_back(i);
    std::vector<size_t> every(frames_of.size());
    for (size_t e = 0; e < every.size(); ++e) every[e] = e;
    std::vector<double> a, b;
    within_episode(frames_of, critic, mc, every, a, b);
    c.within = spearman_correlation(a, b);
    a.clear();
    b.clear();
    within_episode(frames_of, mc_a, mc_b, every, a, b);
    c.within_reliability = split_half_reliability(a, b);
    if (resamples <= 0 || index.size() < 2) return c;
    Rng rng(seed);
    std::vector<double> rhos, withins;
    std::vector<size_t> pick(frames_of.size());
    for (int64_t r = 0; r < resamples; ++r) {
      for (size_t& e : pick) e = static_cast<size_t>(rng.integer(0, static_cast<int64_t>(frames_of.size()) - 1));
      a.clear();
      b.clear();
      for (size_t e : pick) {
        for (size_t i : frames_of[e]) {
          a.push_back(critic[i]);
          b.push_back(mc[i]);
        }
      }
      const double rho = spearman_correlation(a, b);
      if (std::isfinite(rho)) rhos.push_back(rho);
      a.clear();
      b.clear();
      within_episode(frames_of, critic, mc, pick, a, b);
      const double w = spearman_correlation(a, b);
      if (std::isfinite(w)) withins.push_back(w);
    }
    // Mostly undefined resamples: no interval.
    if (rhos.size() * 2 >= static_cast<size_t>(resamples)) {
      c.lo = linear_quantile(rhos, 0.025);
      c.hi = linear_quantile(rhos, 0.975);
    }
    if (withins.size() * 2 >= static_cast<size_t>(resamples)) {
      c.within_lo = linear_quantile(withins, 0.025);
      c.within_hi = linear_quantile(withins, 0.975);
    }
    return c;
  }
};

struct Pool {
  std::set<std::string> episodes;
  std::vector<double> hat, raw, realised, value;
  CorrelationPool all, interior;
  int64_t positives = 0, positives_agree = 0, negatives = 0, negatives_agree = 0;
  int64_t failed_tail = 0, failed_tail_positives = 0;

  void add(const CreditEvalFrame& f) {
    episodes.insert(f.episode);
    hat.push_back(f.cost_hat);
    raw.push_back(f.cost_raw);
    realised.push_back(f.realised);
    value.push_back(f.value_mc);
    all.add(f);
    if (f.interior) interior.add(f);
    const auto pos = static_cast<int16_t>(Condition::kPositive), neg = static_cast<int16_t>(Condition::kNegative);
    if (f.label == pos) {
      ++positives;
      positives_agree += f.label_mc == pos ? 1 : 0;
    }
    if (f.label == neg) {
      ++negatives;
      negatives_agree += f.label_mc == neg ? 1 : 0;
    }
    if (!f.success && !f.interior) {
      ++failed_tail;
      failed_tail_positives += f.label == pos ? 1 : 0;
    }
  }

  CreditEvalGroup group(int64_t task_id, const std::string& task_name, const CreditEvalOptions& options) const {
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
    // The resampling seed depends on the options' seed and the group alone.
    const uint64_t seed = Rng::mix(options.seed ^ Rng::mix(0x424F4F54ULL ^ static_cast<uint64_t>(task_id + 1)));
    const Correlation c = all.correlate(options.bootstrap, seed);
    g.credit_spearman = c.rho;
    g.credit_spearman_lo = c.lo;
    g.credit_spearman_hi = c.hi;
    g.mc_reliability = c.reliability;
    g.within_spearman = c.within;
    g.within_spearman_lo = c.within_lo;
    g.within_spearman_hi = c.within_hi;
    g.within_mc_reliability = c.within_reliability;
    const Correlation ci = interior.correlate(options.bootstrap, Rng::mix(seed));
    g.interior_frames = static_cast<int64_t>(interior.critic.size());
    g.interior_spearman = ci.rho;
    g.interior_spearman_lo = ci.lo;
    g.interior_spearman_hi = ci.hi;
    g.interior_mc_reliability = ci.reliability;
    g.positives = positives;
    g.positives_agree = positives_agree;
    g.positive_precision = ratio(positives_agree, positives);
    g.negatives = negatives;
    g.negatives_agree = negatives_agree;
    g.negative_precision = ratio(negatives_agree, negatives);
    g.failed_tail_frames = failed_tail;
    g.failed_tail_positives = failed_tail_positives;
    return g;
  }
};

nlohmann::json group_json(const CreditEvalGroup& g) {
  return {{"task_id", g.task_id},
          {"task_name", g.task_name},
          {"episodes", g.episodes},
          {"frames", g.frames},
          {"mae_hat_mc", json_number(g.mae_hat_mc)},
          {"mae_raw_mc", json_number(g.mae_raw_mc)},
          {"mae_hat_realised", json_number(g.mae_hat_realised)},
          {"mae_raw_realised", json_number(g.mae_raw_realised)},
          {"mae_realised_mc", json_number(g.mae_realised_mc)},
          {"credit_spearman", json_number(g.credit_spearman)},
          {"credit_spearman_lo", json_number(g.credit_spearman_lo)},
          {"credit_spearman_hi", json_number(g.credit_spearman_hi)},
          {"mc_reliability", json_number(g.mc_reliability)},
          {"within_spearman", json_number(g.within_spearman)},
          {"within_spearman_lo", json_number(g.within_spearman_lo)},
          {"within_spearman_hi", json_number(g.within_spearman_hi)},
          {"within_mc_reliability", json_number(g.within_mc_reliability)},
          {"interior_frames", g.interior_frames},
          {"interior_spearman", json_number(g.interior_spearman)},
          {"interior_spearman_lo", json_number(g.interior_spearman_lo)},
          {"interior_spearman_hi", json_number(g.interior_spearman_hi)},
          {"interior_mc_reliability", json_number(g.interior_mc_reliability)},
          {"failed_tail_frames", g.failed_tail_frames},
          {"failed_tail_positives", g.failed_tail_positives},
          {"positives", g.positives},
          {"positives_agree", g.positives_agree},
          {"positive_precision", json_number(g.positive_precision)},
          {"negatives", g.negatives},
          {"negatives_agree", g.negatives_agree},
          {"negative_precision", json_number(g.negative_precision)}};
}

}  // namespace

namespace {
const EnumNames<AnchorChoice> kAnchorNames = {{AnchorChoice::kPhase, "phase"},
                                              {AnchorChoice::kStratified, "stratified"}};
}  // namespace

std::string anchor_choice_name(AnchorChoice choice) { return enum_name(kAnchorNames, choice); }

AnchorChoice parse_anchor_choice(const std::string& name) {
  return parse_enum_name(kAnchorNames, name, "anchor choice", "--anchors");
}

double split_half_reliability(const std::vector<double>& a, const std::vector<double>& b) {
  const double r = spearman_correlation(a, b);
  if (!std::isfinite(r) || r <= -1.0) return kNaN;
  return 2.0 * r / (1.0 + r);  // Spearman-Brown: the reliability of the mean of both halves
}

std::vector<int64_t> stratified_frames(int64_t length, int64_t k, uint64_t seed) {
  std::vector<int64_t> frames;
  if (length <= 0 || k <= 0) return frames;
  if (k >= length) {
    for (int64_t t = 0; t < length; ++t) frames.push_back(t);
    return frames;
  }
  Rng rng(seed);
  for (int64_t i = 0; i < k; ++i) {
    const int64_t begin = i * length / k, end = (i + 1) * length / k;  // non-empty since k < length
    frames.push_back(rng.integer(begin, end - 1));
  }
  return frames;
}

void validate_credit_eval_options(const CreditEvalOptions& options) {
  if (options.rollouts < 2) {
    throw Error("--rollouts must be at least 2 (its two halves give the reliability), got " +
                    std::to_string(options.rollouts),
                {"", "", "--rollouts"});
  }
  if (options.bootstrap < 0) {
    throw Error("--bootstrap must be >= 0, got " + std::to_string(options.bootstrap), {"", "", "--bootstrap"});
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

namespace {

// Every episode is checked before the first one is read: one clear line, nothing run.
void check_inputs(const EpisodeReader& data, const CreditEvalSources& sources) {
  if (!sources.costs) throw Error("credit eval needs per-frame costs (a critic)");
  if (!sources.cost_model) throw Error("credit eval needs the cost model (gamma, C_fail)");
  if (!sources.policy) throw Error("credit eval needs an action source for the continuations");
  const std::string& file = data.path();
  if (data.episodes().empty()) throw Error("the store has no episodes", {file, "", ""});
  for (const EpisodeInfo& info : data.episodes()) {
    check_restorable(info, file);
    sources.cost_model->c_fail(info.task_id);
    if (sources.labels) {
      auto it = sources.labels->episodes.find(info.name);
      if (it == sources.labels->episodes.end() || !it->second.ints.count("condition")) {
        throw Error("the labels have no `condition` for this demo", {sources.labels_source, info.name, "condition"});
      }
    }
  }
}

// One episode read: the critic's costs and credit over every frame, its anchors and the frames
// whose value is estimated (anchors and their t + H inside the episode).
EpisodeWork read_episode_work(Episode e, size_t index, const CreditEvalSources& sources,
                              const CreditEvalOptions& options, const std::string& file) {
  const RemainingCostModel& costs = *sources.cost_model;
  const int horizon = options.credit.horizon;
  const int64_t T = e.length();
  const ErrorContext where{file, e.info.name, ""};
  if (e.actions.rows() != T || e.actions.row_size() != sim::kActionSize) {
    throw Error("actions must be [T, " + std::to_string(sim::kActionSize) + "] to replay",
                {file, e.info.name, "actions"});
  }
  EpisodeWork w;
  w.info = e.info;
  w.index = index;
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
  // eq (10) from the critic's C_hat (or the cost its source names) over the whole episode.
  if (!c.credit_cost.empty() && static_cast<int64_t>(c.credit_cost.size()) != T) {
    throw Error("the critic returned " + std::to_string(c.credit_cost.size()) + " credit costs for " +
                    std::to_string(T) + " frames",
                where);
  }
  w.credit = episode_credit(c.credit_cost.empty() ? w.cost_hat : c.credit_cost, e.info.success,
                            costs.c_fail(e.info.task_id), costs.gamma(), options.credit);
  if (options.leaderboard) {
    c.cost_hat = w.cost_hat;
    c.cost_raw = w.cost_raw;
    w.source_credit = source_credits(c, e.info, T, costs.c_fail(e.info.task_id), costs.gamma(), options, index);
  }
  const int64_t k = options.frames_per_episode > 0
                        ? options.frames_per_episode
                        : 2 * std::max<int64_t>(1, sim::make_task(e.info.task_id)->num_phases());
  w.anchors = options.anchors == AnchorChoice::kPhase
                  ? credit_eval_frames(w.phase, k)
                  : stratified_frames(T, k, Rng::mix(options.seed ^ Rng::mix(0x414E43ULL ^ w.index)));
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
  return w;
}

// The Monte-Carlo values of one task's value frames: N continuations of each through the
// episode runner, V their mean (and the two halves' means, their spread, their success).
void estimate_values(int64_t task_id, const std::vector<EpisodeWork*>& episodes, const CreditEvalSources& sources,
                     const CreditEvalOptions& options, const std::string& file, CreditEvalResult& result,
                     ProgressBar* bar) {
  sim::EnvOptions env = sources.env;
  env.state = true;  // the replay check compares obs/state; a policy reads only its own keys
  std::vector<sim::EpisodeJob> jobs;
  for (EpisodeWork* w : episodes) {
    for (size_t v = 0; v < w->value_frames.size(); ++v) {
      const int64_t t = w->value_frames[v];
      const float* expected = w->expected_state[v].empty() ? nullptr : w->expected_state[v].data();
      for (int64_t n = 0; n < options.rollouts; ++n) {
        jobs.push_back(sim::EpisodeJob::restored(
            w->info.init_state, w->actions.row(0), t,
            continuation_seed(options.seed, task_id, w->index, options.shared_noise ? -1 : t, n), expected,
            w->info.name));
      }
    }
  }
  std::vector<sim::EpisodeOutcome> outcomes;
  sim::RunnerStats runner;  // the N continuations of a frame replay it once (sim/episode_runner.h)
  try {
    outcomes = sim::run_episode_outcomes(task_id, env, jobs, sources.policy, {options.num_envs, options.num_threads},
                                         [bar] {
                                           if (bar) bar->advance();
                                         },
                                         &runner);
    result.replayed_steps += runner.replayed_steps;
  } catch (const Error& e) {
    throw Error(e.message(), {file, e.context().episode, e.context().key});
  }
  const double gamma = sources.cost_model->gamma(), c_fail = sources.cost_model->c_fail(task_id);
  size_t next = 0;
  for (EpisodeWork* w : episodes) {
    for (int64_t t : w->value_frames) {
      double sum = 0.0, sum_sq = 0.0, successes = 0.0, half_sum[2] = {0.0, 0.0};
      for (int64_t n = 0; n < options.rollouts; ++n, ++next) {
        const sim::EpisodeOutcome& o = outcomes[next];
        const double g = continuation_return(o.steps, o.success, gamma, c_fail);  // eq (2) from frame t
        sum += g;
        sum_sq += g * g;
        half_sum[n % 2] += g;
        successes += o.success ? 1.0 : 0.0;
        result.control_steps += o.steps;
      }
      const int64_t even = (options.rollouts + 1) / 2, odd = options.rollouts / 2;
      w->value_a[t] = half_sum[0] / static_cast<double>(even);
      w->value_b[t] = half_sum[1] / static_cast<double>(odd);
      const double n = static_cast<double>(options.rollouts);
      const double mean = sum / n;  // the Monte-Carlo value V(t)
      w->value[t] = mean;
      w->value_std[t] = std::sqrt(std::max(0.0, sum_sq / n - mean * mean));
      w->value_success[t] = successes / n;
    }
  }
}

// The anchor frames of one episode with the critic's and V's credit and the label under test.
void add_anchor_frames(const EpisodeWork& w, const std::vector<int16_t>& condition, const CreditEvalOptions& options,
                       const RemainingCostModel& costs, std::vector<CreditEvalFrame>& frames) {
  const double gamma = costs.gamma(), c_fail = costs.c_fail(w.info.task_id);
  const int64_t T = w.info.num_samples;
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
    // eq (10) (credit/) with V in place of C_hat, on the whole of N and on each half. V is the
    // value of the time-limited task, so the paper's terminal bootstrap is exact for it.
    const CreditWindow window = credit_window(t, T, options.credit.horizon);
    const double c_term = terminal_cost(w.info.success, c_fail);
    auto mc_credit = [&](const std::map<int64_t, double>& v) {
      return credit_score(v.at(t), window.reaches_end ? c_term : v.at(t + window.steps), window.steps, gamma);
    };
    f.bootstrap_mc = window.reaches_end ? c_term : w.value.at(t + window.steps);
    f.credit_mc = mc_credit(w.value);
    f.credit_mc_a = mc_credit(w.value_a);
    f.credit_mc_b = mc_credit(w.value_b);
    f.interior = !window.reaches_end;
    f.label = condition[static_cast<size_t>(t)];
    frames.push_back(f);
  }
}

// V-based labels per task: the top q_pos of the task's V credits are positive, the bottom q_neg
// negative (the quantile rule of credit/, without protection: the truth has no reason to
// favour demonstrations).
void label_by_value(std::vector<CreditEvalFrame>& all, const CreditConfig& credit) {
  std::map<int64_t, std::vector<CreditEvalFrame*>> frames_by_task;
  for (CreditEvalFrame& f : all) frames_by_task[f.task_id].push_back(&f);
  for (auto& [task_id, frames] : frames_by_task) {
    std::vector<double> s;
    for (const CreditEvalFrame* f : frames) s.push_back(f->credit_mc);
    const double tau_pos = linear_quantile(s, 1.0 - credit.q_pos);
    const double tau_neg = linear_quantile(s, credit.q_neg);
    for (CreditEvalFrame* f : frames) {
      f->label_mc = static_cast<int16_t>(f->credit_mc >= tau_pos   ? Condition::kPositive
                                         : f->credit_mc <= tau_neg ? Condition::kNegative
                                                                   : Condition::kNone);
    }
  }
}

// Each source's credit at the anchors against the MC credit, its top-q_pos precision against
// the MC labels, and the failures' tail positives of its own labels over every frame.
std::vector<CreditLeaderboardRow> rank_sources(const std::vector<EpisodeWork>& work,
                                               const std::vector<CreditEvalFrame>& frames,
                                               const CreditEvalOptions& options) {
  std::vector<CreditLeaderboardRow> rows;
  std::map<std::string, const EpisodeWork*> by_name;
  for (const EpisodeWork& w : work) by_name[w.info.name] = &w;
  const auto& sources = leaderboard_sources();
  for (size_t k = 0; k < sources.size(); ++k) {
    bool offered = true;
    std::vector<EpisodeCredit> credits;
    for (const EpisodeWork& w : work) {
      offered = offered && !w.source_credit.at(k).empty();
      if (offered) credits.push_back({w.info.name, w.info, w.source_credit.at(k)});
    }
    if (!offered) continue;
    CreditConfig config = options.credit;
    config.failure_end = sources[k].failure_end;
    const CreditLabels labels = assign_conditions(credits, config);
    CreditLeaderboardRow row;
    row.source = sources[k].name;
    row.description = sources[k].description;
    for (const auto& [task, th] : labels.thresholds) {
      row.failed_tail_frames += th.failed_tail_frames;
      row.failed_tail_positives += th.failed_tail_positives;
    }
    // The anchors this source gives a credit to (kExcluded: not a failure's tail).
    CorrelationPool all, interior;
    std::map<int64_t, std::vector<std::pair<double, int16_t>>> by_task;  // (credit, MC label)
    for (CreditEvalFrame f : frames) {
      if (config.failure_end == FailureEnd::kExcluded && !f.success && !f.interior) continue;
      f.credit_critic = by_name.at(f.episode)->source_credit.at(k)[static_cast<size_t>(f.frame)];
      all.add(f);
      if (f.interior) interior.add(f);
      by_task[f.task_id].push_back({f.credit_critic, f.label_mc});
    }
    const uint64_t seed = Rng::mix(options.seed ^ Rng::mix(0x4C4242ULL ^ k));  // "LBB"
    const Correlation c = all.correlate(options.bootstrap, seed), ci = interior.correlate(options.bootstrap, seed + 1);
    row.frames = static_cast<int64_t>(all.critic.size());
    row.spearman = c.rho;
    row.spearman_lo = c.lo;
    row.spearman_hi = c.hi;
    row.interior_frames = static_cast<int64_t>(interior.critic.size());
    row.interior_spearman = ci.rho;
    row.interior_spearman_lo = ci.lo;
    row.interior_spearman_hi = ci.hi;
    row.within_spearman = c.within;
    row.within_spearman_lo = c.within_lo;
    row.within_spearman_hi = c.within_hi;
    int64_t top = 0, agree = 0;
    for (const auto& [task, pairs] : by_task) {
      std::vector<double> s;
      for (const auto& p : pairs) s.push_back(p.first);
      const double tau = linear_quantile(s, 1.0 - options.credit.q_pos);
      for (const auto& p : pairs) {
        if (p.first < tau) continue;
        ++top;
        agree += p.second == static_cast<int16_t>(Condition::kPositive) ? 1 : 0;
      }
    }
    row.top_precision = top > 0 ? static_cast<double>(agree) / static_cast<double>(top) : kNaN;
    rows.push_back(row);
  }
  return rows;
}

}  // namespace

CreditEvalResult evaluate_credit(const EpisodeReader& data, const CreditEvalSources& sources,
                                 const CreditEvalOptions& options, bool progress_bar) {
  validate_credit_eval_options(options);
  check_inputs(data, sources);
  const std::string& file = data.path();
  ReadOptions read = sources.read;
  if (!read.only_obs_keys.empty()) read.only_obs_keys.insert(kObsState);  // for the bitwise replay check
  std::vector<EpisodeWork> work;
  std::vector<EpisodeCredit> credits;
  for (const EpisodeInfo& info : data.episodes()) {
    work.push_back(read_episode_work(data.read(info.name, read), work.size(), sources, options, file));
    credits.push_back({info.name, work.back().info, work.back().credit});
  }

  // The labels under test: the given file's, or the method's own rule over every frame.
  CreditLabels recomputed;
  if (!sources.labels) recomputed = assign_conditions(credits, options.credit);
  CreditEvalResult result;
  result.options = options;
  result.gamma = sources.cost_model->gamma();
  result.labels_source = sources.labels ? sources.labels_source : "recomputed";
  std::map<int64_t, std::vector<EpisodeWork*>> by_task;
  for (EpisodeWork& w : work) {
    by_task[w.info.task_id].push_back(&w);
    result.value_frames += static_cast<int64_t>(w.value_frames.size());
  }
  result.continuations = result.value_frames * options.rollouts;
  std::unique_ptr<ProgressBar> bar;
  if (progress_bar) bar = std::make_unique<ProgressBar>("credit eval", result.continuations);
  for (auto& [task_id, episodes] : by_task) estimate_values(task_id, episodes, sources, options, file, result, bar.get());
  if (bar) bar->finish();

  for (const EpisodeWork& w : work) {
    const std::vector<int16_t>& condition = sources.labels
                                                ? sources.labels->episodes.at(w.info.name).ints.at("condition")
                                                : recomputed.condition.at(w.info.name);
    if (static_cast<int64_t>(condition.size()) != w.info.num_samples) {
      throw Error("the labels have " + std::to_string(condition.size()) + " conditions for " +
                      std::to_string(w.info.num_samples) + " frames",
                  {result.labels_source, w.info.name, "condition"});
    }
    add_anchor_frames(w, condition, options, *sources.cost_model, result.frames);
  }
  label_by_value(result.frames, options.credit);
  if (options.leaderboard) result.leaderboard = rank_sources(work, result.frames, options);

  Pool all;
  std::map<int64_t, Pool> pools;
  for (const CreditEvalFrame& f : result.frames) {
    all.add(f);
    pools[f.task_id].add(f);
  }
  for (const auto& [task_id, pool] : pools)
    result.tasks.push_back(pool.group(task_id, sim::make_task(task_id)->name(), options));
  result.overall = all.group(-1, "all", options);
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
    const auto failure_end = labels->string_attrs.find("failure_end");  // absent in older files: the paper's
    opts.credit.failure_end =
        failure_end == labels->string_attrs.end() ? FailureEnd::kTerminal : parse_failure_end(failure_end->second);
    validate_credit_config(opts.credit);
  }
  auto critic = std::make_shared<const Critic>(Critic::load(paths.critic));
  critic->check_compatible(reader);
  // With a cross-fit each episode's costs come from its fold's critic, else from the one critic.
  std::shared_ptr<const CrossFit> fit;
  std::shared_ptr<const FoldCritics> folds;
  if (!paths.cross_fit.empty()) {
    fit = std::make_shared<const CrossFit>(CrossFit::read(paths.cross_fit));
    folds = std::make_shared<const FoldCritics>(load_fold_critics(*fit, paths.cross_fit));
    if (folds->critics.at(0).cost_model().to_json() != critic->cost_model().to_json()) {
      throw Error("the cross-fit's critics and --critic differ in cost model (gamma, C_fail)",
                  {paths.cross_fit, "", ""});
    }
    for (const EpisodeInfo& info : reader.episodes()) {
      folds->critics.at(static_cast<size_t>(fit->fold(info, paths.cross_fit))).check_compatible(reader);
    }
  }
  auto policy = std::make_shared<const Policy>(Policy::load(paths.policy));
  CreditEvalSources sources;
  sources.env = env_options_from_text("auto", 0, policy.get());
  sources.env.state = true;
  check_policy_runs_on(*policy, sources.env, paths.policy);
  sources.policy = make_policy_action_source_factory(policy, policy->config().guidance, paths.policy,
                                                     opts.shared_noise ? RolloutNoise::kPerRow : RolloutNoise::kBatch);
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
  const bool both_heads = critic->config().uses_phase() && critic->config().uses_progress();
  if (opts.leaderboard && typical.empty()) {
    typical = typical_success_lengths(reader.episodes());
    for (const CriticTask& task : critic->tasks()) phases[task.task_id] = task.num_phases;
  }
  const bool leaderboard = opts.leaderboard;
  sources.costs = [critic, fit, folds, cross_fit = paths.cross_fit, file = paths.data, phase_progress, both_heads,
                   leaderboard, typical, phases](const Episode& e) {
    const Critic& c = folds ? folds->critics.at(static_cast<size_t>(fit->fold(e.info, cross_fit))) : *critic;
    CriticPrediction p = c.predict({&e}, file).at(0);
    FrameCosts out{std::move(p.cost_hat), std::move(p.cost_raw), {}, {}, {}};
    std::vector<double> heads;
    if (phase_progress || (leaderboard && both_heads)) {
      heads = potential_cost(p.phase_pred, p.progress_pred, phases.at(e.info.task_id), typical.at(e.info.task_id),
                             e.info.name, "progress_pred");
    }
    if (phase_progress) out.credit_cost = heads;
    if (leaderboard) {
      out.cost_phase_progress = std::move(heads);
      // The store's privileged phase and progress, where it has them (a benchmark store does).
      if (!e.progress_external.empty() && typical.count(e.info.task_id)) {
        out.cost_privileged = privileged_progress_cost(e, typical.at(e.info.task_id));
      }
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
                  {"anchors", anchor_choice_name(options.anchors)},
                  {"rollouts", options.rollouts},
                  {"bootstrap", options.bootstrap},
                  {"shared_noise", options.shared_noise},
                  {"failure_end", failure_end_name(options.credit.failure_end)},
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
                           {"value_mc", json_number(f.value_mc)},
                           {"value_mc_std", json_number(f.value_mc_std)},
                           {"value_mc_success", json_number(f.value_mc_success)},
                           {"realised", json_number(f.realised)},
                           {"cost_hat", json_number(f.cost_hat)},
                           {"cost_raw", json_number(f.cost_raw)},
                           {"credit_critic", json_number(f.credit_critic)},
                           {"credit_mc", json_number(f.credit_mc)},
                           {"bootstrap_mc", json_number(f.bootstrap_mc)},
                           {"credit_mc_a", json_number(f.credit_mc_a)},
                           {"credit_mc_b", json_number(f.credit_mc_b)},
                           {"interior", f.interior},
                           {"label", f.label},
                           {"label_mc", f.label_mc}});
  }
  j["frames"] = std::move(frames_json);
  if (!leaderboard.empty()) {
    nlohmann::json rows = nlohmann::json::array();
    for (const CreditLeaderboardRow& r : leaderboard) {
      rows.push_back({{"source", r.source},
                      {"description", r.description},
                      {"frames", r.frames},
                      {"spearman", json_number(r.spearman)},
                      {"spearman_lo", json_number(r.spearman_lo)},
                      {"spearman_hi", json_number(r.spearman_hi)},
                      {"interior_frames", r.interior_frames},
                      {"interior_spearman", json_number(r.interior_spearman)},
                      {"interior_spearman_lo", json_number(r.interior_spearman_lo)},
                      {"interior_spearman_hi", json_number(r.interior_spearman_hi)},
                      {"within_spearman", json_number(r.within_spearman)},
                      {"within_spearman_lo", json_number(r.within_spearman_lo)},
                      {"within_spearman_hi", json_number(r.within_spearman_hi)},
                      {"top_precision", json_number(r.top_precision)},
                      {"failed_tail_frames", r.failed_tail_frames},
                      {"failed_tail_positives", r.failed_tail_positives}});
    }
    j["leaderboard"] = std::move(rows);
  }
  return j.dump();
}

std::string CreditEvalResult::leaderboard_markdown() const {
  if (leaderboard.empty()) return "";
  auto num = [](double v, const char* format) {
    char buf[32] = "-";
    if (std::isfinite(v)) std::snprintf(buf, sizeof buf, format, v);
    return std::string(buf);
  };
  auto interval = [&](double rho, double lo, double hi) {
    return num(rho, "%.3f") + " [" + num(lo, "%.2f") + ", " + num(hi, "%.2f") + "]";
  };
  std::ostringstream out;
  out << "| credit source | Spearman with MC credit [95%] | interior [95%] | within episodes [95%] | top-"
      << static_cast<int>(100 * options.credit.q_pos + 0.5)
      << "% precision | failures' last H positive | what |\n|---|---|---|---|---|---|---|\n";
  for (const CreditLeaderboardRow& r : leaderboard) {
    const double tail = r.failed_tail_frames > 0 ? 100.0 * static_cast<double>(r.failed_tail_positives) /
                                                       static_cast<double>(r.failed_tail_frames)
                                                 : std::numeric_limits<double>::quiet_NaN();
    out << "| " << r.source << " | " << interval(r.spearman, r.spearman_lo, r.spearman_hi) << " | "
        << interval(r.interior_spearman, r.interior_spearman_lo, r.interior_spearman_hi) << " | "
        << interval(r.within_spearman, r.within_spearman_lo, r.within_spearman_hi) << " | "
        << num(100.0 * r.top_precision, "%.0f%%") << " | " << num(tail, "%.1f%%") << " (" << r.failed_tail_positives
        << "/" << r.failed_tail_frames << ") | " << r.description << " |\n";
  }
  out << "\nMC reliability (split-half, Spearman-Brown): " << num(overall.mc_reliability, "%.2f") << " over "
      << overall.frames << " anchors, " << num(overall.interior_mc_reliability, "%.2f") << " over the "
      << overall.interior_frames << " interior ones, " << num(overall.within_mc_reliability, "%.2f")
      << " within episodes; top-q precision by chance is q.\n";
  return out.str();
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
         "critic's eq (10) credit with V's; P: precision of the labels against V-based labels.\n\n";
  // The correlations with their intervals and the ground truth's own reliability.
  std::snprintf(line, sizeof line, "%-34s | %6s %-22s %5s | %6s %-22s %5s | %-22s %5s | %s\n", "", "frames",
                "rho [95%]", "rel", "inter", "rho interior [95%]", "rel", "rho within [95%]", "rel", "tail pos");
  out << line;
  auto interval = [&](double rho, double lo, double hi) {
    return num(rho, "%.3f") + " [" + num(lo, "%.2f") + ", " + num(hi, "%.2f") + "]";
  };
  auto correlations = [&](const CreditEvalGroup& g, const std::string& name) {
    const std::string tail = std::to_string(g.failed_tail_positives) + "/" + std::to_string(g.failed_tail_frames);
    std::snprintf(line, sizeof line, "%-34s | %6lld %-22s %5s | %6lld %-22s %5s | %-22s %5s | %s\n", name.c_str(),
                  static_cast<long long>(g.frames),
                  interval(g.credit_spearman, g.credit_spearman_lo, g.credit_spearman_hi).c_str(),
                  num(g.mc_reliability, "%.2f").c_str(), static_cast<long long>(g.interior_frames),
                  interval(g.interior_spearman, g.interior_spearman_lo, g.interior_spearman_hi).c_str(),
                  num(g.interior_mc_reliability, "%.2f").c_str(),
                  interval(g.within_spearman, g.within_spearman_lo, g.within_spearman_hi).c_str(),
                  num(g.within_mc_reliability, "%.2f").c_str(), tail.c_str());
    out << line;
  };
  for (const CreditEvalGroup& g : tasks) {
    char name[64];
    std::snprintf(name, sizeof name, "task %2lld %s", static_cast<long long>(g.task_id), g.task_name.c_str());
    correlations(g, name);
  }
  correlations(overall, "overall");
  out << "[95%]: percentile interval over " << options.bootstrap
      << " resamples of episodes; rel: split-half reliability of the MC credit (Spearman-Brown), a ceiling\n"
         "on rho of about sqrt(rel); interior: anchors whose window ends inside the episode; within: credits\n"
         "minus their episode's mean (outcome differences between episodes left out); tail pos: failed\n"
         "episodes' anchors within H of the end that the labels call positive.\n";
  return out.str();
}

}  // namespace pace::eval

#include "credit/credit_labels.h"

#include <algorithm>
#include <cmath>
#include <set>

#include <nlohmann/json.hpp>

#include "core/enum_names.h"
#include "core/error.h"
#include "targets/remaining_cost.h"

namespace pace {

namespace {

bool is_failed_for_protection(const EpisodeInfo& info, const CreditConfig& config) {
  // Demonstrations are protected (always positive) when demos_positive; otherwise an episode
  // is "failed" by its outcome alone.
  if (config.demos_positive && info.source == EpisodeSource::kDemo) return false;
  return !info.success;
}

// The largest F <= candidates with F <= rho * (P + F): failed positives may make up at most a
// fraction rho of the task's positives. Solved in closed form, then nudged by whole steps so
// that rounding of rho * P / (1 - rho) cannot move it past the exact inequality.
int64_t failed_positive_cap(int64_t non_failed_positives, int64_t candidates, double rho) {
  if (rho >= 1.0) return candidates;
  const double p = static_cast<double>(non_failed_positives);
  auto fits = [&](int64_t f) {
    const double fd = static_cast<double>(f);
    return fd <= rho * (p + fd) + 1e-9 * (p + fd + 1.0);
  };
  double closed = std::floor(rho * p / (1.0 - rho));
  int64_t f = std::min<int64_t>(candidates, static_cast<int64_t>(std::max(0.0, closed)));
  while (f > 0 && !fits(f)) --f;
  while (f < candidates && fits(f + 1)) ++f;
  return f;
}

}  // namespace

namespace {
const EnumNames<CreditSource> kCreditSourceNames = {{CreditSource::kCost, "cost"},
                                                    {CreditSource::kPhaseProgress, "phase_progress"}};
}  // namespace

std::string credit_source_name(CreditSource source) { return enum_name(kCreditSourceNames, source); }

CreditSource parse_credit_source(const std::string& name) {
  return parse_enum_name(kCreditSourceNames, name, "credit source", "source");
}

namespace {
const EnumNames<FailureEnd> kFailureEndNames = {
    {FailureEnd::kTerminal, "terminal"}, {FailureEnd::kTruncated, "truncated"}, {FailureEnd::kExcluded, "excluded"}};
}  // namespace

std::string failure_end_name(FailureEnd end) { return enum_name(kFailureEndNames, end); }

FailureEnd parse_failure_end(const std::string& name) {
  return parse_enum_name(kFailureEndNames, name, "failure end", "failure_end");
}

void CreditConfig::overlay(ConfigSection& section) {
  config_fields::TomlOverlay overlay(section);
  fields(overlay);
  section.finish();
  validate_credit_config(*this);
}

void validate_credit_config(const CreditConfig& config) {
  if (config.horizon < 1) {
    throw Error("horizon must be at least 1, got " + std::to_string(config.horizon), {"", "", "horizon"});
  }
  if (!(config.q_pos > 0.0 && config.q_pos < 1.0)) {
    throw Error("q_pos must be in (0, 1), got " + std::to_string(config.q_pos), {"", "", "q_pos"});
  }
  if (!(config.q_neg > 0.0 && config.q_neg < 1.0)) {
    throw Error("q_neg must be in (0, 1), got " + std::to_string(config.q_neg), {"", "", "q_neg"});
  }
  if (!(config.rho_fail >= 0.0 && config.rho_fail <= 1.0)) {
    throw Error("rho_fail must be in [0, 1], got " + std::to_string(config.rho_fail), {"", "", "rho_fail"});
  }
  if (config.cross_fit < 0 || config.cross_fit == 1) {
    throw Error("cross_fit must be 0 (off) or a number of folds >= 2, got " + std::to_string(config.cross_fit),
                {"", "", "cross_fit"});
  }
}

CreditWindow credit_window(int64_t t, int64_t length, int horizon) {
  CreditWindow w;
  w.steps = std::min<int64_t>(horizon, length - t);
  w.reaches_end = t + w.steps >= length;
  return w;
}

double credit_score(double cost_t, double bootstrap, int64_t steps, double gamma) {
  // sum_{i<k} gamma^i and gamma^k by repeated multiplication, in the order eq (2)'s targets use.
  double survival = 0.0, power = 1.0;
  for (int64_t i = 0; i < steps; ++i) {
    survival += power;
    power *= gamma;
  }
  // eq (10); a window that reaches frame T ends on the terminal cost of eq (1) instead of
  // C_hat_{t+H}, exactly as the target of eq (2) does.
  return cost_t - (survival + power * bootstrap);
}

std::vector<double> credit_scores_from_terminal(const std::vector<double>& cost_hat, double terminal_cost,
                                                double gamma, int horizon) {
  if (horizon < 1) throw Error("horizon must be at least 1, got " + std::to_string(horizon), {"", "", "horizon"});
  if (!(gamma > 0.0 && gamma <= 1.0)) {
    throw Error("gamma must be in (0, 1], got " + std::to_string(gamma), {"", "", "gamma"});
  }
  if (!std::isfinite(terminal_cost)) throw Error("terminal cost is not finite", {"", "", "c_term"});
  const int64_t T = static_cast<int64_t>(cost_hat.size());
  for (int64_t t = 0; t < T; ++t) {
    if (!std::isfinite(cost_hat[static_cast<size_t>(t)])) {
      throw Error("cost_hat is not finite at frame " + std::to_string(t), {"", "", "cost_hat"});
    }
  }
  std::vector<double> s(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) {
    const CreditWindow w = credit_window(t, T, horizon);
    const double bootstrap = w.reaches_end ? terminal_cost : cost_hat[static_cast<size_t>(t + w.steps)];
    s[static_cast<size_t>(t)] = credit_score(cost_hat[static_cast<size_t>(t)], bootstrap, w.steps, gamma);
  }
  return s;
}

std::vector<double> credit_scores(const std::vector<double>& cost_hat, bool success, double c_fail, double gamma,
                                  int horizon) {
  if (!success && !(c_fail >= 0.0 && std::isfinite(c_fail))) {
    throw Error("C_fail must be finite and non-negative, got " + std::to_string(c_fail), {"", "", "c_fail"});
  }
  return credit_scores_from_terminal(cost_hat, terminal_cost(success, c_fail), gamma, horizon);
}

std::vector<double> episode_credit(const std::vector<double>& cost, bool success, double c_fail, double gamma,
                                   const CreditConfig& config) {
  std::vector<double> s = credit_scores(cost, success, c_fail, gamma, config.horizon);
  if (success || config.failure_end != FailureEnd::kTruncated || cost.empty()) return s;
  // Time-limit bootstrapping: the windows that pass the last frame see H steps of survival
  // cost and then C_hat_{T-1}, the state at the cut taken to stay put.
  const int64_t T = static_cast<int64_t>(cost.size());
  for (int64_t t = std::max<int64_t>(0, T - config.horizon); t < T; ++t) {
    if (!credit_window(t, T, config.horizon).reaches_end) continue;
    s[static_cast<size_t>(t)] = credit_score(cost[static_cast<size_t>(t)], cost.back(), config.horizon, gamma);
  }
  return s;
}

int64_t excluded_tail_frames(const EpisodeInfo& info, int64_t length, const CreditConfig& config) {
  if (info.success || config.failure_end != FailureEnd::kExcluded) return 0;
  return std::min<int64_t>(config.horizon, length);
}

double linear_quantile(std::vector<double> values, double q) {
  if (values.empty()) throw Error("quantile of an empty set");
  if (!(q >= 0.0 && q <= 1.0)) throw Error("quantile level must be in [0, 1], got " + std::to_string(q));
  std::sort(values.begin(), values.end());
  const double h = static_cast<double>(values.size() - 1) * q;
  const size_t lo = static_cast<size_t>(std::floor(h));
  if (lo + 1 >= values.size()) return values.back();
  const double frac = h - static_cast<double>(lo);
  // frac == 0 returns the order statistic itself, so a threshold equals a data value exactly.
  return frac == 0.0 ? values[lo] : values[lo] + frac * (values[lo + 1] - values[lo]);
}

CreditLabels assign_conditions(const std::vector<EpisodeCredit>& episodes, const CreditConfig& config) {
  validate_credit_config(config);
  CreditLabels labels;
  labels.config = config;

  std::set<std::string> names;
  std::map<int64_t, std::vector<double>> task_credits;
  for (const auto& episode : episodes) {
    if (!names.insert(episode.name).second) throw Error("duplicate demo name", {"", episode.name, "credit"});
    if (episode.info.num_samples != 0 && episode.info.num_samples != static_cast<int64_t>(episode.credit.size())) {
      throw Error("credit has " + std::to_string(episode.credit.size()) + " frames but num_samples is " +
                      std::to_string(episode.info.num_samples),
                  {"", episode.name, "credit"});
    }
    for (size_t t = 0; t < episode.credit.size(); ++t) {
      if (!std::isfinite(episode.credit[t])) {
        throw Error("credit is not finite at frame " + std::to_string(t), {"", episode.name, "credit"});
      }
    }
    // FailureEnd::kExcluded: a failure's last H frames stay out of the thresholds.
    const int64_t kept = static_cast<int64_t>(episode.credit.size()) -
                         excluded_tail_frames(episode.info, static_cast<int64_t>(episode.credit.size()), config);
    auto& all = task_credits[episode.info.task_id];
    all.insert(all.end(), episode.credit.begin(), episode.credit.begin() + kept);
  }

  for (auto& [task_id, credits] : task_credits) {
    if (credits.empty()) continue;  // a task whose episodes are all empty has no thresholds
    TaskThresholds& th = labels.thresholds[task_id];
    th.frames = static_cast<int64_t>(credits.size());
    th.tau_pos = linear_quantile(credits, 1.0 - config.q_pos);
    th.tau_neg = linear_quantile(std::move(credits), config.q_neg);
  }

  // Failed-episode candidates of each task: (credit, episode index, frame), chosen later.
  struct Candidate {
    double credit;
    size_t episode;
    size_t frame;
  };
  std::map<int64_t, std::vector<Candidate>> failed_candidates;
  std::map<int64_t, int64_t> non_failed_positives;

  for (size_t e = 0; e < episodes.size(); ++e) {
    const auto& episode = episodes[e];
    auto& cond = labels.condition[episode.name];
    cond.assign(episode.credit.size(), static_cast<int16_t>(Condition::kNone));
    const size_t kept = episode.credit.size() - static_cast<size_t>(excluded_tail_frames(
                                                    episode.info, static_cast<int64_t>(episode.credit.size()), config));
    if (kept == 0) continue;
    const int64_t task = episode.info.task_id;
    TaskThresholds& th = labels.thresholds.at(task);
    const bool demo = episode.info.source == EpisodeSource::kDemo;
    if (demo) th.demo_frames += static_cast<int64_t>(episode.credit.size());
    const bool protected_demo = config.demos_positive && demo;
    const bool failed = is_failed_for_protection(episode.info, config);
    for (size_t t = 0; t < kept; ++t) {
      const double s = episode.credit[t];
      const bool candidate = s >= th.tau_pos;  // eq (13)
      if (protected_demo) {
        cond[t] = static_cast<int16_t>(Condition::kPositive);
        ++non_failed_positives[task];
        if (!candidate) ++th.demo_frames_forced_positive;
      } else if (candidate && failed) {
        failed_candidates[task].push_back({s, e, t});
      } else if (candidate) {
        cond[t] = static_cast<int16_t>(Condition::kPositive);
        ++non_failed_positives[task];
      } else if (s <= th.tau_neg) {
        cond[t] = static_cast<int16_t>(Condition::kNegative);
      }
    }
  }

  // Protection: failed candidates enter in descending credit order up to the rho_fail cap.
  for (auto& [task, candidates] : failed_candidates) {
    std::stable_sort(candidates.begin(), candidates.end(), [](const Candidate& x, const Candidate& y) {
      if (x.credit != y.credit) return x.credit > y.credit;
      if (x.episode != y.episode) return x.episode < y.episode;
      return x.frame < y.frame;
    });
    TaskThresholds& th = labels.thresholds.at(task);
    th.failed_positive_candidates = static_cast<int64_t>(candidates.size());
    th.failed_positives_kept =
        failed_positive_cap(non_failed_positives[task], static_cast<int64_t>(candidates.size()), config.rho_fail);
    for (int64_t i = 0; i < th.failed_positives_kept; ++i) {
      const Candidate& c = candidates[static_cast<size_t>(i)];
      labels.condition[episodes[c.episode].name][c.frame] = static_cast<int16_t>(Condition::kPositive);
    }
  }

  for (const auto& episode : episodes) {
    auto found = labels.thresholds.find(episode.info.task_id);
    if (episode.credit.empty() || found == labels.thresholds.end()) continue;
    TaskThresholds& th = found->second;
    const std::vector<int16_t>& cond = labels.condition.at(episode.name);
    const int64_t T = static_cast<int64_t>(cond.size());
    const int64_t tail_begin = episode.info.success ? T : T - std::min<int64_t>(config.horizon, T);
    for (int64_t t = 0; t < T; ++t) {
      const int16_t c = cond[static_cast<size_t>(t)];
      if (c == static_cast<int16_t>(Condition::kPositive)) ++th.positives;
      if (c == static_cast<int16_t>(Condition::kNegative)) ++th.negatives;
      if (t >= tail_begin) {
        ++th.failed_tail_frames;
        th.failed_tail_positives += c == static_cast<int16_t>(Condition::kPositive) ? 1 : 0;
      }
    }
  }
  return labels;
}

std::string CreditLabels::thresholds_json() const {
  nlohmann::json j;
  j["config"] = config_fields::fields_to_json(config);
  j["config"]["quantile"] = "linear";
  nlohmann::json tasks = nlohmann::json::object();
  for (const auto& [task_id, th] : thresholds) {
    tasks[std::to_string(task_id)] = {{"tau_pos", th.tau_pos},
                                      {"tau_neg", th.tau_neg},
                                      {"frames", th.frames},
                                      {"positives", th.positives},
                                      {"negatives", th.negatives},
                                      {"failed_positive_candidates", th.failed_positive_candidates},
                                      {"failed_positives_kept", th.failed_positives_kept},
                                      {"failed_tail_frames", th.failed_tail_frames},
                                      {"failed_tail_positives", th.failed_tail_positives},
                                      {"demo_frames", th.demo_frames},
                                      {"demo_frames_forced_positive", th.demo_frames_forced_positive}};
  }
  j["tasks"] = tasks;
  return j.dump();
}

}  // namespace pace

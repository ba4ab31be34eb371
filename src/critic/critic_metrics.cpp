#include "critic/critic_metrics.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>
#include <numeric>

#include "core/error.h"
#include "core/json_number.h"
#include "targets/phase_progress.h"

namespace pace {

namespace {

std::vector<double> average_ranks(const std::vector<double>& x) {
  std::vector<size_t> order(x.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::sort(order.begin(), order.end(), [&](size_t i, size_t j) { return x[i] < x[j]; });
  std::vector<double> ranks(x.size());
  for (size_t i = 0; i < order.size();) {
    size_t j = i;
    while (j + 1 < order.size() && x[order[j + 1]] == x[order[i]]) ++j;
    const double rank = 0.5 * static_cast<double>(i + j) + 1.0;  // mean of ranks i+1..j+1
    for (size_t k = i; k <= j; ++k) ranks[order[k]] = rank;
    i = j + 1;
  }
  return ranks;
}

// Frames pooled into one group (overall or one task).
struct Pool {
  int64_t episodes = 0;
  std::vector<double> target, hat, raw;        // all frames
  std::vector<double> b_target, b_hat, b_raw;  // boundary frames
  int64_t phase_frames = 0, phase_hits = 0, progress_frames = 0;
  double progress_abs = 0.0;
};

double mean_abs_error(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.empty()) return kNaN;
  double sum = 0.0;
  for (size_t i = 0; i < a.size(); ++i) sum += std::abs(a[i] - b[i]);
  return sum / static_cast<double>(a.size());
}

CriticMetricGroup summarise(const Pool& p) {
  CriticMetricGroup g;
  g.episodes = p.episodes;
  g.frames = static_cast<int64_t>(p.target.size());
  g.boundary_frames = static_cast<int64_t>(p.b_target.size());
  g.hat = {mean_abs_error(p.hat, p.target), mean_abs_error(p.b_hat, p.b_target),
           spearman_correlation(p.b_hat, p.b_target)};
  g.raw = {mean_abs_error(p.raw, p.target), mean_abs_error(p.b_raw, p.b_target),
           spearman_correlation(p.b_raw, p.b_target)};
  g.phase_frames = p.phase_frames;
  g.phase_accuracy =
      p.phase_frames > 0 ? static_cast<double>(p.phase_hits) / static_cast<double>(p.phase_frames) : kNaN;
  g.progress_frames = p.progress_frames;
  g.progress_mae = p.progress_frames > 0 ? p.progress_abs / static_cast<double>(p.progress_frames) : kNaN;
  return g;
}

nlohmann::json group_json(const CriticMetricGroup& g) {
  auto figures = [](const CostErrorFigures& f) {
    return nlohmann::json{{"heldout_mae", json_number(f.heldout_mae)},
                          {"boundary_mae", json_number(f.boundary_mae)},
                          {"boundary_spearman", json_number(f.boundary_spearman)}};
  };
  return {{"episodes", g.episodes},
          {"frames", g.frames},
          {"boundary_frames", g.boundary_frames},
          {"cost_hat", figures(g.hat)},
          {"cost_raw", figures(g.raw)},
          {"phase_frames", g.phase_frames},
          {"phase_accuracy", json_number(g.phase_accuracy)},
          {"progress_frames", g.progress_frames},
          {"progress_mae", json_number(g.progress_mae)}};
}

std::string group_line(const std::string& label, const CriticMetricGroup& g) {
  char buf[400];
  std::snprintf(
      buf, sizeof buf,
      "%-10s %5lld ep %7lld fr %6lld bd | C_hat MAE %8.3f  bMAE %8.3f  bRho %6.3f | C_raw MAE %8.3f  bMAE %8.3f  "
      "bRho %6.3f",
      label.c_str(), static_cast<long long>(g.episodes), static_cast<long long>(g.frames),
      static_cast<long long>(g.boundary_frames), g.hat.heldout_mae, g.hat.boundary_mae, g.hat.boundary_spearman,
      g.raw.heldout_mae, g.raw.boundary_mae, g.raw.boundary_spearman);
  std::string line = buf;
  if (g.phase_frames > 0 || g.progress_frames > 0) {
    std::snprintf(buf, sizeof buf, " | phase acc %5.3f  progress MAE %5.3f", g.phase_accuracy, g.progress_mae);
    line += buf;
  }
  return line + "\n";
}

}  // namespace

double spearman_correlation(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) throw Error("spearman_correlation: inputs differ in length");
  if (a.size() < 2) return kNaN;
  std::vector<double> ra = average_ranks(a), rb = average_ranks(b);
  const double n = static_cast<double>(a.size());
  const double ma = std::accumulate(ra.begin(), ra.end(), 0.0) / n;
  const double mb = std::accumulate(rb.begin(), rb.end(), 0.0) / n;
  double sab = 0.0, saa = 0.0, sbb = 0.0;
  for (size_t i = 0; i < ra.size(); ++i) {
    sab += (ra[i] - ma) * (rb[i] - mb);
    saa += (ra[i] - ma) * (ra[i] - ma);
    sbb += (rb[i] - mb) * (rb[i] - mb);
  }
  if (saa <= 0.0 || sbb <= 0.0) return kNaN;
  return sab / std::sqrt(saa * sbb);
}

CriticMetrics compute_critic_metrics(const std::vector<CriticEpisodeResult>& episodes, int64_t boundary_radius) {
  Pool all;
  std::map<int64_t, Pool> tasks;
  std::map<std::string, Pool> outcomes;
  for (const auto& e : episodes) {
    const size_t T = e.target.size();
    if (e.cost_hat.size() != T || e.cost_raw.size() != T || e.phase.size() != T) {
      throw Error("critic metrics: per-frame columns differ in length for task " + std::to_string(e.task_id));
    }
    std::vector<bool> boundary = boundary_mask(e.phase, boundary_radius);
    std::vector<Pool*> pools = {&all, &tasks[e.task_id]};
    if (e.outcome == 0 || e.outcome == 1) pools.push_back(&outcomes[e.outcome == 1 ? "success" : "failure"]);
    for (Pool* p : pools) {
      p->episodes += 1;
      p->target.insert(p->target.end(), e.target.begin(), e.target.end());
      p->hat.insert(p->hat.end(), e.cost_hat.begin(), e.cost_hat.end());
      p->raw.insert(p->raw.end(), e.cost_raw.begin(), e.cost_raw.end());
      if (e.phase_pred.size() == T) {
        for (size_t t = 0; t < T; ++t) {
          if (e.phase[t] < 0 || e.phase_pred[t] < 0) continue;
          p->phase_frames += 1;
          p->phase_hits += e.phase_pred[t] == e.phase[t] ? 1 : 0;
        }
      }
      if (e.progress_pred.size() == T && e.progress_target.size() == T) {
        for (size_t t = 0; t < T; ++t) {
          if (!std::isfinite(e.progress_target[t]) || !std::isfinite(e.progress_pred[t])) continue;
          p->progress_frames += 1;
          p->progress_abs += std::abs(static_cast<double>(e.progress_pred[t]) - e.progress_target[t]);
        }
      }
      for (size_t t = 0; t < T; ++t) {
        if (!boundary[t]) continue;
        p->b_target.push_back(e.target[t]);
        p->b_hat.push_back(e.cost_hat[t]);
        p->b_raw.push_back(e.cost_raw[t]);
      }
    }
  }
  CriticMetrics m;
  m.boundary_radius = boundary_radius;
  m.overall = summarise(all);
  for (const auto& [task, pool] : tasks) m.per_task[task] = summarise(pool);
  for (const auto& [outcome, pool] : outcomes) m.per_outcome[outcome] = summarise(pool);
  return m;
}

std::string CriticMetrics::to_json() const {
  nlohmann::json j;
  j["boundary_radius"] = boundary_radius;
  j["overall"] = group_json(overall);
  j["per_task"] = nlohmann::json::object();
  for (const auto& [task, g] : per_task) j["per_task"][std::to_string(task)] = group_json(g);
  j["per_outcome"] = nlohmann::json::object();
  for (const auto& [outcome, g] : per_outcome) j["per_outcome"][outcome] = group_json(g);
  return j.dump(2);
}

std::string CriticMetrics::to_text() const {
  std::string text = "critic metrics in return units (boundary: +-" + std::to_string(boundary_radius) +
                     " steps of a phase transition)\n";
  text += group_line("all", overall);
  for (const auto& [task, g] : per_task) text += group_line("task " + std::to_string(task), g);
  for (const auto& [outcome, label] : {std::pair{"success", "successes"}, std::pair{"failure", "failures"}}) {
    auto it = per_outcome.find(outcome);
    if (it != per_outcome.end()) text += group_line(label, it->second);
  }
  return text;
}

}  // namespace pace

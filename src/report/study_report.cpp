// The report of a `pace study` folder: see study_report.h.
#include "report/study_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "core/atomic_file.h"
#include "eval/plots.h"

namespace fs = std::filesystem;

namespace pace::report {

namespace {

// A fraction in points (percent of trials), e.g. "64.3"; "-" where undefined.
std::string points(double v, int digits = 1) {
  if (!std::isfinite(v)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, 100.0 * v);
  return buf;
}

std::string signed_points(double v) {
  if (!std::isfinite(v)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%+.1f", 100.0 * v);
  return buf;
}

std::string p_value(double p) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.4g", p);
  return buf;
}

std::string display(const loop::StudyResult& r, const std::string& method) {
  for (const auto& m : r.methods) {
    if (m.name == method) return m.display_name;
  }
  return method;
}

std::string pair_name(const loop::StudyResult& r, const loop::StudyPair& p) {
  return display(r, p.a) + " - " + display(r, p.b);
}

std::string seeds_line(const loop::StudyResult& r) {
  std::ostringstream s;
  s << r.seeds.size() << " training seed" << (r.seeds.size() == 1 ? "" : "s");
  if (r.partial()) s << " (" << r.seeds.size() << " of " << r.seeds_requested << " finished; the others did not run)";
  return s.str();
}

int64_t trials_per_seed(const loop::StudyResult& r) {
  return static_cast<int64_t>(r.task_ids.size()) * r.states_per_task;
}

// Per-seed differences, one panel per pair, with their mean and zero.
bool differences_figure(const loop::StudyResult& r, const std::string& png) {
  std::vector<plots::Panel> panels;
  for (const auto& p : r.pairs) {
    plots::Panel panel;
    panel.title = pair_name(r, p) + ": mean " + signed_points(p.mean) + " points, sign-flip p " + p_value(p.sign_flip_p);
    panel.xlabel = "training seed";
    panel.ylabel = "difference in development SR (points)";
    plots::Series points_series{"per seed", {}, {}, "points pt 7 ps 1.2"};
    for (size_t s = 0; s < r.seeds.size(); ++s) {
      points_series.x.push_back(static_cast<double>(r.seeds[s]));
      points_series.y.push_back(100.0 * p.differences[s]);
    }
    const double lo = static_cast<double>(r.seeds.front()) - 0.5, hi = static_cast<double>(r.seeds.back()) + 0.5;
    plots::Series mean{"mean", {lo, hi}, {100.0 * p.mean, 100.0 * p.mean}, "lines dashtype 2"};
    plots::Series zero{"zero", {lo, hi}, {0.0, 0.0}, "lines lc rgb \"#808080\""};
    panel.series = {points_series, mean, zero};
    panels.push_back(std::move(panel));
  }
  return plots::panel_plot(png, "Per-seed paired differences on the development states", panels);
}

}  // namespace

std::string study_table_text(const loop::StudyResult& r) {
  std::ostringstream t;
  char line[256];
  t << "Development success rate (%), mean +- SE over " << seeds_line(r) << ", " << trials_per_seed(r)
    << " trials per policy\n";
  // Columns as wide as the longest name, so that long display names keep the rows aligned.
  int method_width = 14, pair_width = 26;
  for (const auto& m : r.methods) method_width = std::max(method_width, static_cast<int>(m.display_name.size()));
  for (const auto& p : r.pairs) pair_width = std::max(pair_width, static_cast<int>(pair_name(r, p).size()));
  std::snprintf(line, sizeof line, "%-*s %16s\n", method_width, "Method", "SR");
  t << line;
  for (const auto& m : r.methods) {
    std::snprintf(line, sizeof line, "%-*s %16s\n", method_width, m.display_name.c_str(),
                  (points(m.mean) + " +- " + points(m.se)).c_str());
    t << line;
  }
  if (!r.pairs.empty()) {
    std::snprintf(line, sizeof line, "%-*s %16s %9s %12s %12s\n", pair_width, "Pair (points)", "mean +- SE", "+/-/0",
                  "sign p", "sign-flip p");
    t << line;
    for (const auto& p : r.pairs) {
      const std::string counts =
          std::to_string(p.positive) + "/" + std::to_string(p.negative) + "/" + std::to_string(p.ties);
      std::snprintf(line, sizeof line, "%-*s %16s %9s %12s %12s\n", pair_width, pair_name(r, p).c_str(),
                    (signed_points(p.mean) + " +- " + points(p.se)).c_str(), counts.c_str(), p_value(p.sign_p).c_str(),
                    p_value(p.sign_flip_p).c_str());
      t << line;
    }
  }
  return t.str();
}

std::string write_study_report(const std::string& study_dir) {
  const std::string json_path = loop::study_json_path(study_dir);
  const loop::StudyResult r = loop::study_from_json(read_text_file(json_path), json_path);
  const fs::path dir(study_dir);
  std::ostringstream md;
  md << "# PACE study: " << dir.filename().string() << "\n\n"
     << "Rebuilt from study.json. " << seeds_line(r) << " of one config (hash " << r.config_hash << "): seeds";
  for (int64_t s : r.seeds) md << " " << s;
  md << ". Each seed ran the whole loop (shared pretraining); every method's final policy was evaluated on "
     << trials_per_seed(r) << " development trials: " << r.states_per_task << " initial states per task from state "
     << r.first_state << " (disjoint from the training, validation, evaluation and pretraining states), tasks";
  for (int64_t t : r.task_ids) md << " " << t;
  md << ", episode seed " << r.eval_seed << ".\n";
  if (r.partial()) {
    md << "\n**Partial study**: " << r.seeds.size() << " of " << r.seeds_requested
       << " seeds had finished when this report was written; the statistics are over those alone.\n";
  }
  md << "\n## Success rate per method\n\nDevelopment SR (%), mean +- standard error over the seeds "
        "(sample standard deviation / sqrt(seeds)).\n\n| Method | SR (%) | min | max |\n|---|---|---|---|\n";
  for (const auto& m : r.methods) {
    int64_t lo = m.trials, hi = 0;
    for (int64_t s : m.successes) {
      lo = std::min(lo, s);
      hi = std::max(hi, s);
    }
    const double n = static_cast<double>(m.trials);
    md << "| " << m.display_name << " | " << points(m.mean) << " +- " << points(m.se) << " | "
       << (m.successes.empty() ? "-" : points(lo / n)) << " | " << (m.successes.empty() ? "-" : points(hi / n))
       << " |\n";
  }
  if (!r.pairs.empty()) {
    md << "\n## Paired comparisons over the seeds\n\n"
          "Per seed the difference of development SR (points); mean +- SE over the seeds. Sign test: exact "
          "binomial over the seeds whose difference is not zero (ties dropped, counted in +/-/0). Sign-flip: "
          "exact, every one of the 2^n sign assignments of the per-seed differences counted. Holm: over exactly "
          "these "
       << r.pairs.size() << " pair" << (r.pairs.size() == 1 ? "" : "s") << ", each test on its own.\n\n"
       << "| Pair | mean +- SE (points) | +/-/0 | sign p | sign p (Holm) | sign-flip p | sign-flip p (Holm) |\n"
       << "|---|---|---|---|---|---|---|\n";
    for (const auto& p : r.pairs) {
      md << "| " << pair_name(r, p) << " | " << signed_points(p.mean) << " +- " << points(p.se) << " | "
         << p.positive << "/" << p.negative << "/" << p.ties << " | " << p_value(p.sign_p) << " | "
         << p_value(p.sign_p_holm) << " | " << p_value(p.sign_flip_p) << " | " << p_value(p.sign_flip_p_holm)
         << " |\n";
    }
    md << "\n### Per-seed differences (points)\n\n| Seed |";
    for (const auto& p : r.pairs) md << " " << pair_name(r, p) << " |";
    md << "\n|---|";
    for (size_t i = 0; i < r.pairs.size(); ++i) md << "---|";
    md << "\n";
    for (size_t s = 0; s < r.seeds.size(); ++s) {
      md << "| " << r.seeds[s] << " |";
      for (const auto& p : r.pairs) md << " " << signed_points(p.differences[s]) << " |";
      md << "\n";
    }
  }
  md << "\n## Figure\n\n";
  const fs::path figures = dir / "figures";
  if (r.pairs.empty() || r.seeds.empty()) {
    md << "No pairs to draw.\n";
  } else {
    fs::create_directories(figures);
    if (differences_figure(r, (figures / "study_differences.png").string())) {
      md << "![per-seed differences](figures/study_differences.png)\n";
    } else {
      md << "gnuplot is not installed: no picture.\n";
    }
  }
  const std::string path = (dir / "report.md").string();
  write_text_file_atomically(path, md.str());
  return path;
}

}  // namespace pace::report

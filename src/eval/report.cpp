// The run report: see report.h.
#include "eval/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "eval/plots.h"
#include "eval/statistics.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pace::report {

namespace {

json load_json(const std::string& path) {
  try {
    return json::parse(read_text_file(path));
  } catch (const json::exception& e) {
    throw Error(std::string("bad JSON: ") + e.what(), {path, "", ""});
  }
}

double num(const json& j) { return j.is_null() ? std::nan("") : j.get<double>(); }

// Seeds found as seed_<s> folders, ascending.
std::vector<std::pair<int64_t, fs::path>> seed_dirs(const fs::path& dir) {
  std::vector<std::pair<int64_t, fs::path>> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (e.is_directory() && n.rfind("seed_", 0) == 0) {
      try {
        out.emplace_back(std::stoll(n.substr(5)), e.path());
      } catch (const std::exception&) {
      }
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

// round_<R> folders holding `file`, ascending.
std::vector<std::pair<int64_t, fs::path>> round_dirs(const fs::path& dir, const std::string& file) {
  std::vector<std::pair<int64_t, fs::path>> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (e.is_directory() && n.rfind("round_", 0) == 0 && fs::exists(e.path() / file)) {
      try {
        out.emplace_back(std::stoll(n.substr(6)), e.path());
      } catch (const std::exception&) {
      }
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

void read_eval(const json& j, SeedResult& r, std::map<int64_t, std::string>& names) {
  r.avg_sr = j.at("avg_sr").get<double>();
  r.avg_t = num(j.at("avg_t"));
  for (const auto& [key, t] : j.at("tasks").items()) {
    const int64_t id = std::stoll(key);
    r.trials[id] = t.at("success").get<std::vector<int>>();
    r.task_sr[id] = t.at("sr").get<double>();
    names[id] = t.at("name").get<std::string>();
  }
}

void read_metrics(const json& j, SeedResult& r) {
  const json& hat = j.at("overall").at("cost_hat");
  r.heldout_mae = num(hat.at("heldout_mae"));
  r.boundary_mae = num(hat.at("boundary_mae"));
  r.boundary_spearman = num(hat.at("boundary_spearman"));
  for (const auto& [key, g] : j.at("per_task").items()) r.task_boundary_mae[std::stoll(key)] = num(g.at("cost_hat").at("boundary_mae"));
}

int method_rank(const std::string& m) {
  static const std::vector<std::string> order = {"sft", "filtered-bc", "recap", "pace"};
  auto it = std::find(order.begin(), order.end(), m);
  return it == order.end() ? static_cast<int>(order.size()) : static_cast<int>(it - order.begin());
}

struct MeanStd {
  double mean = std::nan(""), std = std::nan("");
  int64_t n = 0;
};
MeanStd mean_std(const std::vector<double>& v) {
  MeanStd m;
  double s = 0;
  for (double x : v) {
    if (std::isfinite(x)) {
      s += x;
      ++m.n;
    }
  }
  if (m.n == 0) return m;
  m.mean = s / m.n;
  double ss = 0;
  for (double x : v) {
    if (std::isfinite(x)) ss += (x - m.mean) * (x - m.mean);
  }
  // Sample std over training seeds (0 with one seed).
  m.std = m.n > 1 ? std::sqrt(ss / (m.n - 1)) : 0.0;
  return m;
}

std::string fmt_ms(const MeanStd& m, double scale, int digits) {
  if (m.n == 0) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f +- %.*f", digits, m.mean * scale, digits, m.std * scale);
  return buf;
}

std::string fmt(double v, int digits) {
  if (!std::isfinite(v)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

std::string fmt_p(double p) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.4g", p);
  return buf;
}

std::vector<double> collect(const MethodResults& m, double SeedResult::*field) {
  std::vector<double> v;
  for (const auto& s : m.seeds) v.push_back(s.*field);
  return v;
}

// Task-wise SR of a method, mean over seeds.
std::map<int64_t, double> task_sr_mean(const MethodResults& m) {
  std::map<int64_t, std::vector<double>> per;
  for (const auto& s : m.seeds) {
    for (const auto& [t, sr] : s.task_sr) per[t].push_back(sr);
  }
  std::map<int64_t, double> out;
  for (const auto& [t, v] : per) out[t] = mean_std(v).mean;
  return out;
}

}  // namespace

const MethodResults* RunResults::find(const std::string& method) const {
  for (const auto& m : methods) {
    if (m.method == method) return &m;
  }
  return nullptr;
}

RunResults load_run_results(const std::string& run_dir) {
  RunResults out;
  out.run_dir = run_dir;
  const fs::path run(run_dir);
  const auto shared = seed_dirs(run / "shared");
  if (shared.empty()) throw Error("not a pace loop run folder (no shared/seed_*/round_0)", {run_dir, "", ""});
  // Round 0 per seed: the SFT rows and every method's starting point.
  std::map<int64_t, SeedResult> round0;
  for (const auto& [seed, dir] : shared) {
    const fs::path e = dir / "round_0" / "eval.json";
    if (!fs::exists(e)) continue;
    SeedResult r;
    r.seed = seed;
    r.heldout_mae = r.boundary_mae = r.boundary_spearman = std::nan("");
    read_eval(load_json(e.string()), r, out.task_names);
    r.sr_per_round[0] = r.avg_sr;
    round0[seed] = r;
  }
  if (round0.empty()) throw Error("no evaluated round 0 (shared/seed_*/round_0/eval.json)", {run_dir, "", ""});
  MethodResults sft;
  sft.method = "sft";
  for (const auto& [seed, r] : round0) sft.seeds.push_back(r);
  out.methods.push_back(sft);

  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(run)) {
    const std::string n = e.path().filename().string();
    if (e.is_directory() && n != "shared" && n != "figures" && n != "sft") names.push_back(n);
  }
  std::sort(names.begin(), names.end(),
            [](const std::string& a, const std::string& b) { return std::make_pair(method_rank(a), a) < std::make_pair(method_rank(b), b); });
  for (const auto& name : names) {
    MethodResults m;
    m.method = name;
    for (const auto& [seed, sdir] : seed_dirs(run / name)) {
      const auto rounds = round_dirs(sdir, "eval.json");
      if (rounds.empty() || !round0.count(seed)) continue;
      SeedResult r;
      r.seed = seed;
      r.sr_per_round[0] = round0[seed].avg_sr;
      for (const auto& [round, rdir] : rounds) {
        SeedResult tmp;
        std::map<int64_t, std::string> ignored;
        read_eval(load_json((rdir / "eval.json").string()), tmp, ignored);
        r.sr_per_round[round] = tmp.avg_sr;
        if (fs::exists(rdir / "router.json")) {
          json d = load_json((rdir / "router.json").string());
          m.router.push_back({seed, round, d.value("choice", std::string("?")), d.value("success_rate", 0.0),
                              d.value("reason", std::string())});
        }
        if (fs::exists(rdir / "curriculum_prcfg" / "eval.json") && fs::exists(rdir / "curriculum_facd" / "eval.json")) {
          CurriculumRow c{seed, round, "", 0.0, 0.0};
          c.prcfg_sr = load_json((rdir / "curriculum_prcfg" / "eval.json").string()).at("avg_sr").get<double>();
          c.facd_sr = load_json((rdir / "curriculum_facd" / "eval.json").string()).at("avg_sr").get<double>();
          if (fs::exists(rdir / "router.json")) c.router_choice = load_json((rdir / "router.json").string()).value("choice", std::string());
          m.curriculum.push_back(c);
        }
      }
      const fs::path last = rounds.back().second;
      r.round = rounds.back().first;
      read_eval(load_json((last / "eval.json").string()), r, out.task_names);
      r.heldout_mae = r.boundary_mae = r.boundary_spearman = std::nan("");
      if (fs::exists(last / "critic_metrics.json")) read_metrics(load_json((last / "critic_metrics.json").string()), r);
      m.seeds.push_back(r);
    }
    if (!m.seeds.empty()) out.methods.push_back(m);
  }
  return out;
}

std::string main_table_text(const RunResults& results) {
  std::ostringstream o;
  char line[256];
  std::snprintf(line, sizeof line, "%-18s %-18s %-18s %-18s %-18s\n", "Method", "Avg SR (%)", "AvgT (steps)", "Held-out MAE",
                "Boundary MAE");
  o << line << std::string(90, '-') << "\n";
  for (const auto& m : results.methods) {
    std::snprintf(line, sizeof line, "%-18s %-18s %-18s %-18s %-18s\n", m.method.c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::avg_sr)), 100.0, 1).c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::avg_t)), 1.0, 1).c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::heldout_mae)), 1.0, 2).c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::boundary_mae)), 1.0, 2).c_str());
    o << line;
  }
  return o.str();
}

std::vector<Comparison> compare_methods(const RunResults& results) {
  std::vector<Comparison> out;
  const MethodResults* pace = results.find("pace");
  if (!pace) return out;
  for (const std::string other : {"recap", "sft"}) {
    const MethodResults* b = results.find(other);
    if (!b) continue;
    Comparison c;
    c.a = "pace";
    c.b = other;
    // Wilcoxon over task-wise SRs (mean over seeds), tasks both methods have.
    auto sa = task_sr_mean(*pace), sb = task_sr_mean(*b);
    std::vector<double> va, vb;
    for (const auto& [t, v] : sa) {
      if (sb.count(t)) {
        va.push_back(v);
        vb.push_back(sb[t]);
      }
    }
    WilcoxonResult w = wilcoxon_signed_rank(va, vb);
    c.wilcoxon_w = w.w;
    c.wilcoxon_p = w.p;
    c.wilcoxon_n = w.n;
    // Sign-flip over (seed, task) evaluation blocks; Fisher on the pooled trials.
    std::vector<double> ba, bb;
    for (const auto& s : pace->seeds) {
      for (const auto& s2 : b->seeds) {
        if (s2.seed != s.seed) continue;
        for (const auto& [t, trials] : s.trials) {
          auto it = s2.trials.find(t);
          if (it == s2.trials.end()) continue;
          ba.push_back(s.task_sr.at(t));
          bb.push_back(s2.task_sr.at(t));
          for (int x : trials) (x ? c.a_succ : c.a_fail)++;
          for (int x : it->second) (x ? c.b_succ : c.b_fail)++;
        }
      }
    }
    SignFlipResult sf = sign_flip_test(ba, bb);
    c.signflip_p = sf.p;
    c.signflip_n = sf.n;
    FisherResult f = fisher_exact(c.a_succ, c.a_fail, c.b_succ, c.b_fail);
    c.fisher_p = f.p;
    c.odds_ratio = f.odds_ratio;
    out.push_back(c);
  }
  // Holm across the comparisons, per test.
  std::vector<double> pw, ps, pf;
  for (const auto& c : out) {
    pw.push_back(c.wilcoxon_p);
    ps.push_back(c.signflip_p);
    pf.push_back(c.fisher_p);
  }
  auto hw = holm_adjust(pw), hs = holm_adjust(ps), hf = holm_adjust(pf);
  for (size_t i = 0; i < out.size(); ++i) {
    out[i].wilcoxon_holm = hw[i];
    out[i].signflip_holm = hs[i];
    out[i].fisher_holm = hf[i];
  }
  return out;
}

std::string write_report(const std::string& run_dir) {
  RunResults r = load_run_results(run_dir);
  const fs::path run(run_dir);
  const fs::path figures = run / "figures";
  fs::create_directories(figures);
  std::ostringstream md;
  md << "# PACE loop report: " << run.filename().string() << "\n\n"
     << "Rebuilt by `pace report` from the artefacts in this folder. SR on the fixed evaluation states, "
        "mean +- std over training seeds; AvgT over successful episodes; critic MAEs (return units) of the "
        "final round's critic on the shared validation episodes.\n\n";
  md << "## Main table\n\n| Method | Avg SR (%) | AvgT | Held-out MAE | Boundary MAE | Boundary rho | seeds |\n"
        "|---|---|---|---|---|---|---|\n";
  for (const auto& m : r.methods) {
    md << "| " << m.method << " | " << fmt_ms(mean_std(collect(m, &SeedResult::avg_sr)), 100.0, 1) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::avg_t)), 1.0, 1) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::heldout_mae)), 1.0, 2) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::boundary_mae)), 1.0, 2) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::boundary_spearman)), 1.0, 3) << " | " << m.seeds.size() << " |\n";
  }
  // Task-wise SR and Boundary MAE.
  md << "\n## Task-wise SR (%)\n\n| Task |";
  for (const auto& m : r.methods) md << ' ' << m.method << " |";
  md << "\n|---|";
  for (size_t i = 0; i < r.methods.size(); ++i) md << "---|";
  md << "\n";
  std::vector<std::map<int64_t, double>> srs;
  for (const auto& m : r.methods) srs.push_back(task_sr_mean(m));
  for (const auto& [t, name] : r.task_names) {
    md << "| " << t << " " << name << " |";
    for (const auto& s : srs) md << ' ' << (s.count(t) ? fmt(100.0 * s.at(t), 1) : "-") << " |";
    md << "\n";
  }
  md << "\n## Task-wise Boundary MAE\n\n| Task |";
  std::vector<const MethodResults*> critics;
  for (const auto& m : r.methods) {
    if (!m.seeds.empty() && std::isfinite(m.seeds[0].boundary_mae)) critics.push_back(&m);
  }
  for (auto* m : critics) md << ' ' << m->method << " |";
  md << "\n|---|";
  for (size_t i = 0; i < critics.size(); ++i) md << "---|";
  md << "\n";
  std::vector<std::map<int64_t, double>> bmae(critics.size());
  for (size_t i = 0; i < critics.size(); ++i) {
    std::map<int64_t, std::vector<double>> per;
    for (const auto& s : critics[i]->seeds) {
      for (const auto& [t, v] : s.task_boundary_mae) per[t].push_back(v);
    }
    for (const auto& [t, v] : per) bmae[i][t] = mean_std(v).mean;
  }
  for (const auto& [t, name] : r.task_names) {
    md << "| " << t << " " << name << " |";
    for (const auto& b : bmae) md << ' ' << (b.count(t) ? fmt(b.at(t), 2) : "-") << " |";
    md << "\n";
  }
  // SR per round.
  md << "\n## Avg SR (%) per round\n\n| Method | seed |";
  int64_t max_round = 0;
  for (const auto& m : r.methods) {
    for (const auto& s : m.seeds) max_round = std::max(max_round, s.sr_per_round.rbegin()->first);
  }
  for (int64_t k = 0; k <= max_round; ++k) md << " round " << k << " |";
  md << "\n|---|---|";
  for (int64_t k = 0; k <= max_round; ++k) md << "---|";
  md << "\n";
  for (const auto& m : r.methods) {
    for (const auto& s : m.seeds) {
      md << "| " << m.method << " | " << s.seed << " |";
      for (int64_t k = 0; k <= max_round; ++k) {
        auto it = s.sr_per_round.find(k);
        md << ' ' << (it == s.sr_per_round.end() ? "-" : fmt(100.0 * it->second, 1)) << " |";
      }
      md << "\n";
    }
  }
  // Router decisions.
  bool any_router = false;
  for (const auto& m : r.methods) any_router |= !m.router.empty();
  if (any_router) {
    md << "\n## Router decisions (PPD)\n\n| Method | seed | round | incoming SR | choice | reason |\n|---|---|---|---|---|---|\n";
    for (const auto& m : r.methods) {
      for (const auto& d : m.router) {
        md << "| " << m.method << " | " << d.seed << " | " << d.round << " | " << fmt(100.0 * d.success_rate, 1) << "% | "
           << d.choice << " | " << d.reason << " |\n";
      }
    }
  }
  bool any_curriculum = false;
  for (const auto& m : r.methods) any_curriculum |= !m.curriculum.empty();
  if (any_curriculum) {
    md << "\n## Curriculum ablation (paper Table 3)\n\nBoth objectives distilled from the same incoming checkpoint, "
          "Delta_R, labels and update budget; the loop continued with the router's choice.\n\n"
          "| Method | seed | round | router | PR-CFG SR (%) | FACD SR (%) |\n|---|---|---|---|---|---|\n";
    for (const auto& m : r.methods) {
      for (const auto& c : m.curriculum) {
        md << "| " << m.method << " | " << c.seed << " | " << c.round << " | " << c.router_choice << " | "
           << fmt(100.0 * c.prcfg_sr, 1) << " | " << fmt(100.0 * c.facd_sr, 1) << " |\n";
      }
    }
  }
  // Statistics.
  auto comps = compare_methods(r);
  if (!comps.empty()) {
    md << "\n## Statistics (exact, two-sided; Holm across the comparisons of each test)\n\n"
          "| Comparison | Wilcoxon W (n) | p | Holm | sign-flip blocks | p | Holm | Fisher (succ/fail) | OR | p | Holm |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const auto& c : comps) {
      md << "| " << c.a << " vs " << c.b << " | " << fmt(c.wilcoxon_w, 1) << " (" << c.wilcoxon_n << ") | "
         << fmt_p(c.wilcoxon_p) << " | " << fmt_p(c.wilcoxon_holm) << " | " << c.signflip_n << " | " << fmt_p(c.signflip_p)
         << " | " << fmt_p(c.signflip_holm) << " | " << c.a_succ << "/" << c.a_fail << " vs " << c.b_succ << "/" << c.b_fail
         << " | " << fmt(c.odds_ratio, 2) << " | " << fmt_p(c.fisher_p) << " | " << fmt_p(c.fisher_holm) << " |\n";
    }
    md << "\nWilcoxon: signed-rank over task-wise SRs (mean over seeds; zero differences dropped). Sign-flip: "
          "over (seed, task) evaluation blocks. Fisher: pooled trials.\n";
  }
  // Pictures.
  std::vector<std::string> pictures;
  if (plots::gnuplot_available()) {
    // Figure 1: raw vs corrected remaining cost against the target (first seed's PACE critic).
    for (const std::string method : {"pace", "recap"}) {
      const MethodResults* m = r.find(method);
      if (!m || m->seeds.empty()) continue;
      const fs::path curves = run / method / ("seed_" + std::to_string(m->seeds[0].seed)) /
                              ("round_" + std::to_string(m->seeds[0].round)) / "curves.json";
      if (!fs::exists(curves)) continue;
      json j = load_json(curves.string());
      for (const std::string kind : {"success", "failure"}) {
        if (!j.contains(kind)) continue;
        const json& e = j[kind];
        auto target = e.at("target").get<std::vector<double>>();
        std::vector<double> x(target.size());
        for (size_t t = 0; t < x.size(); ++t) x[t] = static_cast<double>(t);
        std::vector<plots::Series> s = {{"target y_t", x, target, "lines"},
                                        {"raw C_raw", x, e.at("cost_raw").get<std::vector<double>>(), "lines"},
                                        {"corrected C_hat", x, e.at("cost_hat").get<std::vector<double>>(), "lines"}};
        const std::string png = "fig1_" + method + "_" + kind + ".png";
        plots::line_plot((figures / png).string(),
                         method + " critic, " + kind + " episode (" + e.at("task_name").get<std::string>() + ")", "frame t",
                         "remaining cost (steps)", s);
        pictures.push_back(png);
      }
    }
    std::vector<std::string> cats, series;
    std::vector<std::vector<double>> vals;
    for (const auto& [t, name] : r.task_names) cats.push_back(name);
    for (size_t i = 0; i < r.methods.size(); ++i) {
      series.push_back(r.methods[i].method);
      std::vector<double> v;
      for (const auto& [t, name] : r.task_names) v.push_back(srs[i].count(t) ? 100.0 * srs[i].at(t) : 0.0);
      vals.push_back(v);
    }
    plots::bar_plot((figures / "task_sr.png").string(), "Task-wise SR", "SR (%)", cats, series, vals);
    pictures.push_back("task_sr.png");
    if (!critics.empty()) {
      std::vector<std::string> cs;
      std::vector<std::vector<double>> bv;
      for (size_t i = 0; i < critics.size(); ++i) {
        cs.push_back(critics[i]->method);
        std::vector<double> v;
        for (const auto& [t, name] : r.task_names) v.push_back(bmae[i].count(t) ? bmae[i].at(t) : 0.0);
        bv.push_back(v);
      }
      plots::bar_plot((figures / "task_boundary_mae.png").string(), "Task-wise Boundary MAE", "MAE (steps)", cats, cs, bv);
      pictures.push_back("task_boundary_mae.png");
    }
    std::vector<plots::Series> rounds;
    for (const auto& m : r.methods) {
      std::map<int64_t, std::vector<double>> per;
      for (const auto& s : m.seeds) {
        for (const auto& [k, v] : s.sr_per_round) per[k].push_back(100.0 * v);
      }
      plots::Series s{m.method, {}, {}, "linespoints"};
      for (const auto& [k, v] : per) {
        s.x.push_back(static_cast<double>(k));
        s.y.push_back(mean_std(v).mean);
      }
      // SFT is the round-0 policy: drawn as a flat reference across the rounds.
      if (m.method == "sft" && !s.y.empty() && max_round > 0) {
        s.x.push_back(static_cast<double>(max_round));
        s.y.push_back(s.y.front());
        s.style = "lines dashtype 2";
      }
      rounds.push_back(s);
    }
    plots::line_plot((figures / "sr_per_round.png").string(), "Avg SR per round (mean over seeds)", "round", "SR (%)", rounds);
    pictures.push_back("sr_per_round.png");
  }
  md << "\n## Figures\n\n";
  if (pictures.empty()) md << "gnuplot is not installed: no pictures.\n";
  for (const auto& p : pictures) md << "![" << p << "](figures/" << p << ")\n\n";
  const std::string path = (run / "report.md").string();
  write_text_file_atomically(path, md.str());
  return path;
}

}  // namespace pace::report

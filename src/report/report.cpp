// The run report: see report.h.
#include "report/report.h"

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
#include "eval/rollout_evaluation.h"
#include "eval/statistics.h"
#include "loop/machine_record.h"
#include "loop/methods.h"
#include "loop/run_folder.h"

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

// Reads one JSON artefact of a run and hands it to `use`: a file whose fields are missing or
// of other types is one error naming it (nlohmann's exceptions and std::stoll's name neither
// the file nor the field's place).
template <class F>
auto with_json(const std::string& path, F&& use) {
  const json j = load_json(path);
  try {
    return use(j);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw Error(std::string("unexpected content (corrupt or edited file?): ") + e.what(), {path, "", ""});
  }
}

double num(const json& j) { return j.is_null() ? std::nan("") : j.get<double>(); }

// An evaluation's Avg SR, AvgT and per-task trials into `r`; task names into `names`.
void read_eval(const eval::EvalResult& e, SeedResult& r, std::map<int64_t, std::string>& names) {
  r.avg_sr = e.success_rate;
  r.avg_t = e.avg_t_steps;
  for (const auto& t : e.tasks) {
    r.trials[t.task_id] = std::vector<int>(t.success.begin(), t.success.end());
    r.task_sr[t.task_id] = t.success_rate;
    names[t.task_id] = t.task_name;
  }
}

void read_metrics(const json& j, SeedResult& r) {
  const json& hat = j.at("overall").at("cost_hat");
  r.heldout_mae = num(hat.at("heldout_mae"));
  r.boundary_mae = num(hat.at("boundary_mae"));
  r.boundary_spearman = num(hat.at("boundary_spearman"));
  for (const auto& [key, g] : j.at("per_task").items()) {
    r.task_boundary_mae[std::stoll(key)] = num(g.at("cost_hat").at("boundary_mae"));
  }
  if (j.contains("per_outcome")) {
    for (const auto& [key, g] : j.at("per_outcome").items()) {
      r.outcome_mae[key] = {num(g.at("cost_hat").at("heldout_mae")), num(g.at("cost_hat").at("boundary_mae"))};
    }
  }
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

namespace {

// Rounds 1..R of one method and seed: SR of each evaluated round, router decisions and
// credit evaluations of every distilled round (`[eval] every_round = false` evaluates only
// the last), the curriculum ablation, and the last evaluated round's evaluation and critic
// metrics.
bool load_method_seed(const std::string& run_dir, const std::string& method, int64_t seed, const SeedResult& round0,
                      MethodResults& m, RunResults& out) {
  const auto evaluated = loop::method_rounds_with(run_dir, method, seed, loop::kEvalFile);
  if (evaluated.empty()) return false;
  SeedResult r;
  r.seed = seed;
  r.sr_per_round[0] = round0.avg_sr;
  for (int round : evaluated) {
    const std::string dir = loop::method_round_dir(run_dir, method, seed, round);
    r.sr_per_round[round] = eval::EvalResult::load(loop::round_file(dir, loop::kEvalFile)).success_rate;
  }
  for (int round : loop::method_rounds_with(run_dir, method, seed, loop::kPolicyFile)) {
    const std::string dir = loop::method_round_dir(run_dir, method, seed, round);
    const std::string router = loop::round_file(dir, loop::kRouterFile);
    if (fs::exists(router)) {
      m.router.push_back(with_json(router, [&](const json& d) {
        return RouterRow{seed, round, d.value("choice", std::string("?")), d.value("success_rate", 0.0),
                         d.value("reason", std::string())};
      }));
    }
    const std::string credit = loop::round_file(dir, loop::kCreditEvalFile);
    if (fs::exists(credit)) {
      m.credit_eval.push_back(with_json(credit, [&](const json& j) {
        const json& o = j.at("overall");
        return CreditEvalRow{seed, round, o.value("frames", int64_t{0}), num(o.at("mae_hat_mc")),
                             num(o.at("mae_raw_mc")), num(o.at("mae_realised_mc")), num(o.at("credit_spearman")),
                             num(o.at("positive_precision")), num(o.at("negative_precision"))};
      }));
    }
    const std::string prcfg = loop::round_file(loop::curriculum_dir(dir, "prcfg"), loop::kEvalFile);
    const std::string facd = loop::round_file(loop::curriculum_dir(dir, "facd"), loop::kEvalFile);
    if (fs::exists(prcfg) && fs::exists(facd)) {
      CurriculumRow c{seed, round, "", 0.0, 0.0};
      c.prcfg_sr = eval::EvalResult::load(prcfg).success_rate;
      c.facd_sr = eval::EvalResult::load(facd).success_rate;
      if (fs::exists(router)) {
        c.router_choice = with_json(router, [](const json& d) { return d.value("choice", std::string()); });
      }
      m.curriculum.push_back(c);
    }
  }
  r.round = evaluated.back();
  const std::string last = loop::method_round_dir(run_dir, method, seed, evaluated.back());
  read_eval(eval::EvalResult::load(loop::round_file(last, loop::kEvalFile)), r, out.task_names);
  r.heldout_mae = r.boundary_mae = r.boundary_spearman = std::nan("");
  const std::string metrics = loop::round_file(last, loop::kCriticMetricsFile);
  if (fs::exists(metrics)) with_json(metrics, [&r](const json& j) { read_metrics(j, r); });
  m.seeds.push_back(r);
  return true;
}

}  // namespace

RunResults load_run_results(const std::string& run_dir) {
  RunResults out;
  out.run_dir = run_dir;
  const auto shared = loop::shared_seeds(run_dir);
  if (shared.empty()) throw Error("not a pace loop run folder (no shared/seed_*/round_0)", {run_dir, "", ""});
  // Round 0 per seed: the SFT rows and every method's starting point.
  std::map<int64_t, SeedResult> round0;
  for (int64_t seed : shared) {
    const std::string e = loop::round_file(loop::shared_round0_dir(run_dir, seed), loop::kEvalFile);
    if (!fs::exists(e)) continue;
    SeedResult r;
    r.seed = seed;
    r.heldout_mae = r.boundary_mae = r.boundary_spearman = std::nan("");
    read_eval(eval::EvalResult::load(e), r, out.task_names);
    r.sr_per_round[0] = r.avg_sr;
    round0[seed] = r;
  }
  if (round0.empty()) throw Error("no evaluated round 0 (shared/seed_*/round_0/eval.json)", {run_dir, "", ""});
  // Every registered method with results, in report order; the round-0 method's rows are round 0.
  for (const loop::MethodSpec& spec : loop::method_specs()) {
    MethodResults m;
    m.method = spec.name;
    m.display_name = spec.display_name;
    if (spec.round0_only) {
      for (const auto& [seed, r] : round0) m.seeds.push_back(r);
    } else {
      for (int64_t seed : loop::method_seeds(run_dir, spec.name)) {
        if (round0.count(seed)) load_method_seed(run_dir, spec.name, seed, round0.at(seed), m, out);
      }
    }
    if (!m.seeds.empty()) out.methods.push_back(m);
  }
  return out;
}

std::string main_table_text(const RunResults& results) {
  std::ostringstream o;
  char line[256];
  std::snprintf(line, sizeof line, "%-18s %-18s %-18s %-18s %-18s\n", "Method", "Avg SR (%)", "AvgT (steps)",
                "Held-out MAE", "Boundary MAE");
  o << line << std::string(90, '-') << "\n";
  for (const auto& m : results.methods) {
    std::snprintf(line, sizeof line, "%-18s %-18s %-18s %-18s %-18s\n", m.display_name.c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::avg_sr)), 100.0, 1).c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::avg_t)), 1.0, 1).c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::heldout_mae)), 1.0, 2).c_str(),
                  fmt_ms(mean_std(collect(m, &SeedResult::boundary_mae)), 1.0, 2).c_str());
    o << line;
  }
  return o.str();
}

namespace {

Comparison compare_pair(const MethodResults& a, const MethodResults& b) {
  Comparison c;
  c.a = a.method;
  c.b = b.method;
  // Wilcoxon over task-wise SRs (mean over seeds), tasks both methods have.
  auto sa = task_sr_mean(a), sb = task_sr_mean(b);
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
  for (const auto& s : a.seeds) {
    for (const auto& s2 : b.seeds) {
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
  return c;
}

}  // namespace

std::vector<Comparison> compare_methods(const RunResults& results) {
  std::vector<Comparison> out;
  for (const loop::MethodSpec& spec : loop::method_specs()) {
    const MethodResults* a = results.find(spec.name);
    if (!a) continue;
    for (const std::string& other : spec.compared_with) {
      if (const MethodResults* b = results.find(other)) out.push_back(compare_pair(*a, *b));
    }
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

namespace {

// The report's parts, each a Markdown section of report.md. Methods appear under their
// display names (the paper's spelling); file and folder names keep the short ids.

std::string display_name(const RunResults& r, const std::string& method) {
  const MethodResults* m = r.find(method);
  return m ? m->display_name : method;
}

// Task-wise means over seeds, computed once for the tables and the pictures.
struct TaskTables {
  std::vector<std::map<int64_t, double>> sr;  // per method of RunResults::methods
  std::vector<const MethodResults*> critics;  // methods with critic metrics
  std::vector<std::map<int64_t, double>> boundary_mae;  // per entry of `critics`
  int64_t max_round = 0;
};

TaskTables task_tables(const RunResults& r) {
  TaskTables t;
  for (const auto& m : r.methods) t.sr.push_back(task_sr_mean(m));
  for (const auto& m : r.methods) {
    if (!m.seeds.empty() && std::isfinite(m.seeds[0].boundary_mae)) t.critics.push_back(&m);
  }
  for (const MethodResults* m : t.critics) {
    std::map<int64_t, std::vector<double>> per;
    for (const auto& s : m->seeds) {
      for (const auto& [task, v] : s.task_boundary_mae) per[task].push_back(v);
    }
    std::map<int64_t, double> mean;
    for (const auto& [task, v] : per) mean[task] = mean_std(v).mean;
    t.boundary_mae.push_back(mean);
  }
  for (const auto& m : r.methods) {
    for (const auto& s : m.seeds) t.max_round = std::max(t.max_round, s.sr_per_round.rbegin()->first);
  }
  return t;
}

void main_table_md(const RunResults& r, std::ostream& md) {
  md << "## Main table\n\n| Method | Avg SR (%) | AvgT | Held-out MAE | Boundary MAE | Boundary rho | seeds |\n"
        "|---|---|---|---|---|---|---|\n";
  for (const auto& m : r.methods) {
    md << "| " << m.display_name << " | " << fmt_ms(mean_std(collect(m, &SeedResult::avg_sr)), 100.0, 1) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::avg_t)), 1.0, 1) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::heldout_mae)), 1.0, 2) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::boundary_mae)), 1.0, 2) << " | "
       << fmt_ms(mean_std(collect(m, &SeedResult::boundary_spearman)), 1.0, 3) << " | " << m.seeds.size() << " |\n";
  }
}

// One row per task, one column per method: `values[i]` of `methods[i]`, "-" where missing.
void task_table_md(const RunResults& r, const std::vector<const MethodResults*>& methods,
                   const std::vector<std::map<int64_t, double>>& values, double scale, int digits, std::ostream& md) {
  md << "| Task |";
  for (const MethodResults* m : methods) md << ' ' << m->display_name << " |";
  md << "\n|---|";
  for (size_t i = 0; i < methods.size(); ++i) md << "---|";
  md << "\n";
  for (const auto& [t, name] : r.task_names) {
    md << "| " << t << " " << name << " |";
    for (const auto& v : values) md << ' ' << (v.count(t) ? fmt(scale * v.at(t), digits) : "-") << " |";
    md << "\n";
  }
}

void sr_per_round_md(const RunResults& r, int64_t max_round, std::ostream& md) {
  md << "\n## Avg SR (%) per round\n\n| Method | seed |";
  for (int64_t k = 0; k <= max_round; ++k) md << " round " << k << " |";
  md << "\n|---|---|";
  for (int64_t k = 0; k <= max_round; ++k) md << "---|";
  md << "\n";
  for (const auto& m : r.methods) {
    for (const auto& s : m.seeds) {
      md << "| " << m.display_name << " | " << s.seed << " |";
      for (int64_t k = 0; k <= max_round; ++k) {
        auto it = s.sr_per_round.find(k);
        md << ' ' << (it == s.sr_per_round.end() ? "-" : fmt(100.0 * it->second, 1)) << " |";
      }
      md << "\n";
    }
  }
}

// The final critics' error split by the validation episode's outcome: a value scored against
// the one realised return carries the other outcome's share on every frame, which no
// correction removes; within an outcome is where phase and progress can help.
void outcome_mae_md(const RunResults& r, std::ostream& md) {
  bool any = false;
  for (const auto& m : r.methods) {
    for (const auto& s : m.seeds) any |= !s.outcome_mae.empty();
  }
  if (!any) return;
  md << "\n## Critic error by outcome\n\nThe final round's C_hat on the shared validation episodes, split by the "
        "episode's outcome (mean +- std over seeds; return units).\n\n"
        "| Method | successes Held-out MAE | successes Boundary MAE | failures Held-out MAE | failures Boundary MAE |\n"
        "|---|---|---|---|---|\n";
  for (const auto& m : r.methods) {
    std::map<std::string, std::vector<double>> held, boundary;
    for (const auto& s : m.seeds) {
      for (const auto& [outcome, mae] : s.outcome_mae) {
        held[outcome].push_back(mae.first);
        boundary[outcome].push_back(mae.second);
      }
    }
    if (held.empty()) continue;
    md << "| " << m.display_name << " |";
    for (const char* outcome : {"success", "failure"}) {
      md << ' ' << fmt_ms(mean_std(held[outcome]), 1.0, 2) << " | " << fmt_ms(mean_std(boundary[outcome]), 1.0, 2)
         << " |";
    }
    md << "\n";
  }
}

void router_md(const RunResults& r, std::ostream& md) {
  bool any = false;
  for (const auto& m : r.methods) any |= !m.router.empty();
  if (!any) return;
  md << "\n## Router decisions (PPD)\n\n| Method | seed | round | incoming SR | choice | reason |\n"
        "|---|---|---|---|---|---|\n";
  for (const auto& m : r.methods) {
    for (const auto& d : m.router) {
      md << "| " << m.display_name << " | " << d.seed << " | " << d.round << " | " << fmt(100.0 * d.success_rate, 1)
         << "% | " << d.choice << " | " << d.reason << " |\n";
    }
  }
}

void curriculum_md(const RunResults& r, std::ostream& md) {
  bool any = false;
  for (const auto& m : r.methods) any |= !m.curriculum.empty();
  if (!any) return;
  md << "\n## Curriculum ablation (paper Table 3)\n\nBoth objectives distilled from the same incoming checkpoint, "
        "Delta_R, labels and update budget; the loop continued with the router's choice.\n\n"
        "| Method | seed | round | router | PR-CFG SR (%) | FACD SR (%) |\n|---|---|---|---|---|---|\n";
  for (const auto& m : r.methods) {
    for (const auto& c : m.curriculum) {
      md << "| " << m.display_name << " | " << c.seed << " | " << c.round << " | " << c.router_choice << " | "
         << fmt(100.0 * c.prcfg_sr, 1) << " | " << fmt(100.0 * c.facd_sr, 1) << " |\n";
    }
  }
}

// `pace credit eval` per round: the critic against Monte-Carlo values of the incoming policy.
void credit_eval_md(const RunResults& r, std::ostream& md) {
  bool any = false;
  for (const auto& m : r.methods) any |= !m.credit_eval.empty();
  if (!any) return;
  md << "\n## Credit against Monte-Carlo ground truth (`pace credit eval`)\n\n"
        "Each round's critic on its Delta_R: at sampled frames the incoming policy is rolled out again from the "
        "restored state, V is the mean remaining cost (eq (2)). MAEs in return units; |y - V| is the outcome "
        "noise of the single realised return; rho is the Spearman correlation of the critic's eq (10) credit "
        "with the credit from V; P(pos) / P(neg): precision of the critic's labels against V-based labels.\n\n"
        "| Method | seed | round | frames | MAE C_hat-V | MAE C_raw-V | MAE y-V | rho | P(pos) | P(neg) |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& m : r.methods) {
    for (const auto& c : m.credit_eval) {
      md << "| " << m.display_name << " | " << c.seed << " | " << c.round << " | " << c.frames << " | "
         << fmt(c.mae_hat_mc, 2) << " | " << fmt(c.mae_raw_mc, 2) << " | " << fmt(c.mae_realised_mc, 2) << " | "
         << fmt(c.credit_spearman, 3) << " | " << fmt(100.0 * c.positive_precision, 1) << "% | "
         << fmt(100.0 * c.negative_precision, 1) << "% |\n";
    }
  }
}

// One figure per method: the credit-eval figures across rounds (mean over seeds).
void credit_eval_figures(const RunResults& r, const fs::path& figures, std::vector<std::string>& pictures) {
  for (const auto& m : r.methods) {
    if (m.credit_eval.empty()) continue;
    std::map<int64_t, std::vector<const CreditEvalRow*>> per_round;
    for (const auto& c : m.credit_eval) per_round[c.round].push_back(&c);
    auto series = [&](const std::string& title, double CreditEvalRow::*field) {
      plots::Series s{title, {}, {}, "linespoints"};
      for (const auto& [round, rows] : per_round) {
        std::vector<double> v;
        for (const auto* c : rows) {
          if (!std::isnan(c->*field)) v.push_back(c->*field);
        }
        if (v.empty()) continue;
        s.x.push_back(static_cast<double>(round));
        s.y.push_back(mean_std(v).mean);
      }
      return s;
    };
    const std::string png = "credit_eval_" + m.method + ".png";
    plots::line_plot(
        (figures / png).string(), m.display_name + ": critic against Monte-Carlo values", "round", "MAE (steps)",
        {series("MAE C_hat - V", &CreditEvalRow::mae_hat_mc), series("MAE C_raw - V", &CreditEvalRow::mae_raw_mc),
         series("MAE y - V (outcome noise)", &CreditEvalRow::mae_realised_mc)});
    pictures.push_back(png);
  }
}

void statistics_md(const RunResults& r, std::ostream& md) {
  auto comps = compare_methods(r);
  if (comps.empty()) return;
  md << "\n## Statistics (exact, two-sided; Holm across the comparisons of each test)\n\n"
        "| Comparison | Wilcoxon W (n) | p | Holm | sign-flip blocks | p | Holm | Fisher (succ/fail) | OR | p | Holm "
        "|\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& c : comps) {
    md << "| " << display_name(r, c.a) << " vs " << display_name(r, c.b) << " | " << fmt(c.wilcoxon_w, 1) << " ("
       << c.wilcoxon_n << ") | " << fmt_p(c.wilcoxon_p) << " | " << fmt_p(c.wilcoxon_holm) << " | " << c.signflip_n
       << " | " << fmt_p(c.signflip_p) << " | " << fmt_p(c.signflip_holm) << " | " << c.a_succ << "/" << c.a_fail
       << " vs " << c.b_succ << "/" << c.b_fail << " | " << fmt(c.odds_ratio, 2) << " | " << fmt_p(c.fisher_p) << " | "
       << fmt_p(c.fisher_holm) << " |\n";
  }
  md << "\nWilcoxon: signed-rank over task-wise SRs (mean over seeds; zero differences dropped). Sign-flip: "
        "over (seed, task) evaluation blocks. Fisher: pooled trials.\n";
}

// [eval] videos: per method the filmed evaluation (the first seed with videos, its last
// round; round 0 for SFT), one success and one failure per task, with contact sheets.
void videos_md(const RunResults& r, std::ostream& md) {
  struct Row {
    const MethodResults* method;
    int64_t seed, round;
    json videos;
    std::string dir;  // the round folder, relative to the run folder
  };
  std::vector<Row> rows;
  for (const auto& m : r.methods) {
    for (const auto& s : m.seeds) {
      const std::string dir = loop::method_round_dir(r.run_dir, m.method, s.seed, static_cast<int>(s.round));
      const std::string index = loop::videos_index_path(dir);
      if (!fs::exists(index)) continue;
      rows.push_back({&m, s.seed, s.round, with_json(index, [](const json& j) { return j.at("videos"); }),
                      fs::relative(dir, r.run_dir).string()});
      break;
    }
  }
  if (rows.empty()) return;
  md << "\n## Rollout videos\n\nEvaluation episodes replayed and filmed (`[eval] videos`): agentview and "
        "eye-in-hand side by side; under them the phase of each frame so far (privileged, one colour per phase), "
        "the outcome (grey running, green success, red step limit) and, for methods with a critic, its C_hat along "
        "the episode with a white cursor at the current frame. Contact sheets: six frames evenly spaced.\n\n"
        "| Method | seed | round | Task | success | failure |\n|---|---|---|---|---|---|\n";
  auto cell = [](const Row& row, int64_t task, bool success) {
    for (const auto& v : row.videos) {
      if (v.at("task_id").get<int64_t>() != task || v.at("success").get<bool>() != success) continue;
      std::string out = "[MP4](" + row.dir + "/" + v.at("video").get<std::string>() + ")";
      const std::string sheet = v.value("contact_sheet", std::string());
      if (!sheet.empty()) out += " [frames](" + row.dir + "/" + sheet + ")";
      return out + " " + std::to_string(v.at("frames").get<int64_t>()) + " frames";
    }
    return std::string("-");
  };
  for (const Row& row : rows) {
    for (const auto& [task, name] : r.task_names) {
      md << "| " << row.method->display_name << " | " << row.seed << " | " << row.round << " | " << task << " " << name
         << " | " << cell(row, task, true) << " | " << cell(row, task, false) << " |\n";
    }
  }
  md << "\n";
  for (const Row& row : rows) {
    for (const auto& v : row.videos) {
      const std::string sheet = v.value("contact_sheet", std::string());
      if (sheet.empty()) continue;
      md << row.method->display_name << ", task " << v.at("task_name").get<std::string>() << ", "
         << (v.at("success").get<bool>() ? "success" : "failure") << ":\n\n![" << sheet << "](" << row.dir << "/"
         << sheet << ")\n\n";
    }
  }
}

// Figure 1: raw vs corrected remaining cost against the target (first seed's critic).
void critic_figures(const RunResults& r, const fs::path& figures, std::vector<std::string>& pictures) {
  for (const loop::MethodSpec& spec : loop::method_specs()) {
    const MethodResults* m = r.find(spec.name);
    if (!spec.critic_figure || !m || m->seeds.empty()) continue;
    const std::string curves = loop::round_file(
        loop::method_round_dir(r.run_dir, spec.name, m->seeds[0].seed, static_cast<int>(m->seeds[0].round)),
        loop::kCurvesFile);
    if (!fs::exists(curves)) continue;
    with_json(curves, [&](const json& j) {
      for (const std::string kind : {"success", "failure"}) {
        if (!j.contains(kind)) continue;
        const json& e = j[kind];
        const auto target = e.at("target").get<std::vector<double>>();
        // curves.json from before the phases were stored: no boundaries drawn.
        const auto phase =
            e.contains("phase") ? e.at("phase").get<std::vector<int16_t>>() : std::vector<int16_t>(target.size(), -1);
        const std::string png = "fig1_" + spec.name + "_" + kind + ".png";
        plots::remaining_cost_plot(
            (figures / png).string(),
            spec.display_name + " critic, " + kind + " episode (" + e.at("task_name").get<std::string>() + ")", target,
            e.at("cost_raw").get<std::vector<double>>(), e.at("cost_hat").get<std::vector<double>>(), phase);
        pictures.push_back(png);
      }
    });
  }
}

// Task-wise SR and Boundary MAE bars, SR per round.
void summary_figures(const RunResults& r, const TaskTables& t, const fs::path& figures,
                     std::vector<std::string>& pictures) {
  std::vector<std::string> cats, series;
  std::vector<std::vector<double>> vals;
  for (const auto& [task, name] : r.task_names) cats.push_back(name);
  for (size_t i = 0; i < r.methods.size(); ++i) {
    series.push_back(r.methods[i].display_name);
    std::vector<double> v;
    for (const auto& [task, name] : r.task_names) v.push_back(t.sr[i].count(task) ? 100.0 * t.sr[i].at(task) : 0.0);
    vals.push_back(v);
  }
  plots::bar_plot((figures / "task_sr.png").string(), "Task-wise SR", "SR (%)", cats, series, vals);
  pictures.push_back("task_sr.png");
  if (!t.critics.empty()) {
    std::vector<std::string> cs;
    std::vector<std::vector<double>> bv;
    for (size_t i = 0; i < t.critics.size(); ++i) {
      cs.push_back(t.critics[i]->display_name);
      std::vector<double> v;
      for (const auto& [task, name] : r.task_names) {
        v.push_back(t.boundary_mae[i].count(task) ? t.boundary_mae[i].at(task) : 0.0);
      }
      bv.push_back(v);
    }
    plots::bar_plot((figures / "task_boundary_mae.png").string(), "Task-wise Boundary MAE", "MAE (steps)", cats, cs,
                    bv);
    pictures.push_back("task_boundary_mae.png");
  }
  std::vector<plots::Series> rounds;
  for (const auto& m : r.methods) {
    std::map<int64_t, std::vector<double>> per;
    for (const auto& s : m.seeds) {
      for (const auto& [k, v] : s.sr_per_round) per[k].push_back(100.0 * v);
    }
    plots::Series s{m.display_name, {}, {}, "linespoints"};
    for (const auto& [k, v] : per) {
      s.x.push_back(static_cast<double>(k));
      s.y.push_back(mean_std(v).mean);
    }
    // The round-0 policy (SFT) is drawn as a flat reference across the rounds.
    const loop::MethodSpec* spec = loop::find_method_spec(m.method);
    if (spec && spec->round0_only && !s.y.empty() && t.max_round > 0) {
      s.x.push_back(static_cast<double>(t.max_round));
      s.y.push_back(s.y.front());
      s.style = "lines dashtype 2";
    }
    rounds.push_back(s);
  }
  plots::line_plot((figures / "sr_per_round.png").string(), "Avg SR per round (mean over seeds)", "round", "SR (%)",
                   rounds);
  pictures.push_back("sr_per_round.png");
}

}  // namespace

namespace {
// The kernels the run was computed on (loop/machine_record.h): a seed repeats a figure only on
// the same ones.
void machine_md(const std::string& run_dir, std::ostream& md) {
  std::vector<ComputeKernels> starts;
  try {
    starts = loop::read_machine_record(run_dir);
  } catch (const Error& e) {
    // The figures are still the run's: the report says the record is unreadable, and goes on.
    md << "\n## Machine\n\nThe machine record could not be read: " << e.what() << "\n";
    return;
  }
  if (starts.empty()) return;
  md << "\n## Machine\n\nComputed on " << describe(starts.front())
     << ". A seed repeats these figures bit for bit on the same kernels; other kernels round differently and "
        "training amplifies the difference, so the same config and seeds on other kernels give other figures "
        "(`pace` pins portable ones unless PACE_KERNELS=native; docs/results.md, \"Same config, same seed, same "
        "figures\").\n";
  // A resume on another CPU with the same kernels rounds alike: only changes of kernels count.
  std::vector<std::string> changes;
  for (size_t i = 1; i < starts.size(); ++i) {
    if (!loop::same_kernels(starts[i], starts[i - 1])) changes.push_back(describe(starts[i]));
  }
  if (!changes.empty()) {
    md << "\nResumed on other kernels:";
    for (size_t i = 0; i < changes.size(); ++i) md << (i > 0 ? ";" : "") << " " << changes[i];
    md << ". The rounds computed after a change are not those of an uninterrupted run.\n";
  }
}
}  // namespace

std::string write_report(const std::string& run_dir) {
  const RunResults r = load_run_results(run_dir);
  const TaskTables tables = task_tables(r);
  const fs::path run(run_dir);
  const fs::path figures = run / "figures";
  fs::create_directories(figures);
  std::ostringstream md;
  md << "# PACE loop report: " << run.filename().string() << "\n\n"
     << "Rebuilt by `pace report` from the artefacts in this folder. SR on the fixed evaluation states, "
        "mean +- std over training seeds; AvgT over successful episodes; critic MAEs (return units) of the "
        "final round's critic on the shared validation episodes.\n\n";
  main_table_md(r, md);
  machine_md(run_dir, md);
  std::vector<const MethodResults*> all;
  for (const auto& m : r.methods) all.push_back(&m);
  md << "\n## Task-wise SR (%)\n\n";
  task_table_md(r, all, tables.sr, 100.0, 1, md);
  md << "\n## Task-wise Boundary MAE\n\n";
  task_table_md(r, tables.critics, tables.boundary_mae, 1.0, 2, md);
  outcome_mae_md(r, md);
  sr_per_round_md(r, tables.max_round, md);
  router_md(r, md);
  curriculum_md(r, md);
  credit_eval_md(r, md);
  statistics_md(r, md);
  videos_md(r, md);
  std::vector<std::string> pictures;
  if (plots::gnuplot_available()) {
    critic_figures(r, figures, pictures);
    summary_figures(r, tables, figures, pictures);
    credit_eval_figures(r, figures, pictures);
  }
  md << "\n## Figures\n\n";
  if (pictures.empty()) md << "gnuplot is not installed: no pictures.\n";
  for (const auto& p : pictures) md << "![" << p << "](figures/" << p << ")\n\n";
  const std::string path = (run / "report.md").string();
  write_text_file_atomically(path, md.str());
  return path;
}

}  // namespace pace::report

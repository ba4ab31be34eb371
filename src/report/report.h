#pragma once
// The run report, rebuilt from the artefacts of a `pace loop` run folder
// alone (eval.json, critic_metrics.json, router.json, curves.json): the main table, task-wise
// SR and Boundary MAE, the critic and curriculum ablations when run, the router's decisions
// per round, and the exact statistics (src/eval/statistics.h). It sits above src/loop, whose
// run folder it reads. Torch-free.
//
//   RunResults r = load_run_results("runs/demo");
//   std::cout << main_table_text(r);
//   write_report("runs/demo");   // runs/demo/report.md + PNGs under runs/demo/figures/
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace pace::report {

// One method's final-round results for one training seed.
struct SeedResult {
  int64_t seed = 0;
  int64_t round = 0;
  double avg_sr = 0.0;
  double avg_t = 0.0;  // NaN without successes
  std::map<int64_t, std::vector<int>> trials;  // per task, success per evaluation state
  std::map<int64_t, double> task_sr;
  double heldout_mae = 0.0;   // NaN for methods without a critic
  double boundary_mae = 0.0;
  double boundary_spearman = 0.0;
  std::map<int64_t, double> task_boundary_mae;
  // C_hat's Held-out and Boundary MAE on the successful and on the failed validation
  // episodes ("success", "failure"; absent in metrics written before the split existed).
  std::map<std::string, std::pair<double, double>> outcome_mae;
  std::map<int64_t, double> sr_per_round;  // round -> Avg SR (round 0 = the shared SFT policy)
};

struct RouterRow {
  int64_t seed = 0;
  int64_t round = 0;
  std::string choice;
  double success_rate = 0.0;
  std::string reason;
};

struct CurriculumRow {  // paper Table 3: both objectives from the same incoming checkpoint
  int64_t seed = 0;
  int64_t round = 0;
  std::string router_choice;
  double prcfg_sr = 0.0;
  double facd_sr = 0.0;
};

struct CreditEvalRow {  // `pace credit eval` of one round's critic on its Delta_R (overall figures)
  int64_t seed = 0;
  int64_t round = 0;
  int64_t frames = 0;
  double mae_hat_mc = 0.0, mae_raw_mc = 0.0, mae_realised_mc = 0.0;
  double credit_spearman = 0.0;  // NaN when undefined
  double positive_precision = 0.0, negative_precision = 0.0;
};

struct MethodResults {
  std::string method;
  std::string display_name;  // loop::MethodSpec::display_name
  std::vector<SeedResult> seeds;
  std::vector<RouterRow> router;
  std::vector<CurriculumRow> curriculum;
  std::vector<CreditEvalRow> credit_eval;
};

struct RunResults {
  std::string run_dir;
  std::map<int64_t, std::string> task_names;
  std::vector<MethodResults> methods;  // in the registry's report order (loop/methods.h)
  const MethodResults* find(const std::string& method) const;
};

// Reads every registered method found in the run folder, through the loop's run-folder paths
// (loop/run_folder.h) and eval::EvalResult; a method folder with no evaluated round is
// skipped. A run folder without the shared round 0 is a pace::Error naming it.
RunResults load_run_results(const std::string& run_dir);

// The main table as aligned text: method, Avg SR, AvgT, Held-out MAE, Boundary MAE
// (mean +- std over training seeds; "-" for methods without a critic).
std::string main_table_text(const RunResults& results);

// A comparison of two methods with the exact tests (Holm applied across the comparisons).
struct Comparison {
  std::string a, b;
  double wilcoxon_w = 0.0, wilcoxon_p = 1.0;
  int64_t wilcoxon_n = 0;
  double signflip_p = 1.0;
  int64_t signflip_n = 0;
  double fisher_p = 1.0, odds_ratio = 0.0;
  int64_t a_succ = 0, a_fail = 0, b_succ = 0, b_fail = 0;
  double wilcoxon_holm = 1.0, signflip_holm = 1.0, fisher_holm = 1.0;
};
// Each method against its MethodSpec::compared_with (PACE vs ReCAP and vs SFT), those present:
// Wilcoxon over task-wise SRs (mean over seeds), sign-flip over (seed, task) evaluation
// blocks, Fisher on pooled trials.
std::vector<Comparison> compare_methods(const RunResults& results);

// Writes RUN/report.md and its pictures (gnuplot, when installed) atomically; returns the
// report's path.
std::string write_report(const std::string& run_dir);

}  // namespace pace::report

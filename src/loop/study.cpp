// `pace study`: see study.h for the folder and how the seeds are spread over ranks.
#include "loop/study.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <tuple>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json_number.h"
#include "core/log.h"
#include "core/log_file.h"
#include "core/progress.h"
#include "dist/environment.h"
#include "dist/process_group.h"
#include "eval/rollout_evaluation.h"
#include "eval/statistics.h"
#include "loop/loop.h"
#include "loop/loop_config.h"
#include "loop/methods.h"
#include "loop/rank_sync.h"
#include "loop/run_folder.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace pace::loop {

std::string study_json_path(const std::string& study_dir) { return (fs::path(study_dir) / "study.json").string(); }
std::string study_seed_dir(const std::string& study_dir, int64_t seed) {
  return (fs::path(study_dir) / seed_dir_name(seed)).string();
}
std::string development_result_path(const std::string& study_dir, int64_t seed, const std::string& method) {
  return (fs::path(study_seed_dir(study_dir, seed)) / "development" / (method + ".json")).string();
}
std::string seed_done_path(const std::string& study_dir, int64_t seed) {
  return (fs::path(study_seed_dir(study_dir, seed)) / "seed_done.json").string();
}

namespace {

// A seed is finished for these methods when its seed_done.json and every method's development
// result exist: a resume that adds methods runs the finished seeds' loops again for the new
// methods only (the loop keeps every finished step). `exists` answers for one path.
template <class Exists>
bool seed_finished(const std::string& study_dir, int64_t seed, const std::vector<std::string>& methods,
                   const Exists& exists) {
  if (!exists(seed_done_path(study_dir, seed))) return false;
  for (const std::string& m : methods) {
    if (!exists(development_result_path(study_dir, seed, m))) return false;
  }
  return true;
}

std::string pretrain_run_dir(const std::string& study_dir) { return (fs::path(study_dir) / "pretrain").string(); }

// Mean and standard error (sample sd / sqrt(n)) of `values`; SE is NaN for one value.
std::pair<double, double> mean_se(const std::vector<double>& values) {
  const double n = static_cast<double>(values.size());
  double sum = 0.0;
  for (double v : values) sum += v;
  const double mean = sum / n;
  if (values.size() < 2) return {mean, std::nan("")};
  double ss = 0.0;
  for (double v : values) ss += (v - mean) * (v - mean);
  return {mean, std::sqrt(ss / (n - 1.0)) / std::sqrt(n)};
}

// What json_number wrote, read back: null as NaN.
double read_number(const json& j) { return j.is_null() ? std::nan("") : j.get<double>(); }

// The pairs "a:b" of [study] pairs as indices into the study's methods; none configured:
// every method against the first.
std::vector<std::pair<size_t, size_t>> resolve_pairs(const std::vector<std::string>& configured,
                                                     const std::vector<std::string>& methods,
                                                     const std::string& config_path) {
  const auto index = [&](const std::string& name, const std::string& pair) {
    const auto it = std::find(methods.begin(), methods.end(), name);
    if (it == methods.end()) {
      std::string list;
      for (const auto& m : methods) list += (list.empty() ? "" : ", ") + m;
      throw Error("pair '" + pair + "' names " + name + ", which is not a method of the study (" + list + ")",
                  {config_path, "", "study.pairs"});
    }
    return static_cast<size_t>(it - methods.begin());
  };
  std::vector<std::pair<size_t, size_t>> out;
  if (configured.empty()) {
    for (size_t m = 1; m < methods.size(); ++m) out.emplace_back(m, 0);
    return out;
  }
  for (const std::string& pair : configured) {
    const size_t colon = pair.find(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 == pair.size()) {
      throw Error("pair '" + pair + "' is not of the form a:b (the difference a - b)",
                  {config_path, "", "study.pairs"});
    }
    const size_t a = index(pair.substr(0, colon), pair), b = index(pair.substr(colon + 1), pair);
    if (a == b) throw Error("pair '" + pair + "' compares a method with itself", {config_path, "", "study.pairs"});
    out.emplace_back(a, b);
  }
  return out;
}

// The final policy of a method in a seed's run folder: round 0's for SFT, else the last round's.
std::string final_policy(const std::string& seed_dir, const MethodSpec& spec, int64_t seed, int rounds) {
  const std::string dir =
      spec.round0_only ? shared_round0_dir(seed_dir, seed) : method_round_dir(seed_dir, spec.name, seed, rounds);
  return round_file(dir, kPolicyFile);
}

// The ranks must run one study: the same config, folder, methods, seeds and flags.
std::string study_options_text(const StudyOptions& o, const std::string& hash, const std::vector<std::string>& methods,
                               const std::vector<int64_t>& seeds) {
  std::string mine = "config " + hash + ", --out " + o.out_dir + ", methods";
  for (const auto& m : methods) mine += " " + m;
  mine += ", seeds";
  for (int64_t s : seeds) mine += " " + std::to_string(s);
  return mine + (o.resume ? ", --resume" : "") + (o.finished_only ? ", --finished-only" : "");
}

class StudyRunner {
 public:
  StudyRunner(const StudyOptions& o, LoopConfig config, std::vector<std::string> methods, bool progress)
      : o_(o), c_(std::move(config)), methods_(std::move(methods)), progress_(progress) {}

  // The pretrained policy and visual encoder, in RUN/pretrain (a loop folder of no seeds).
  void pretrain() const {
    LoopOptions lo = loop_options(pretrain_run_dir(o_.out_dir));
    lo.seeds = std::vector<int64_t>{};
    run_loop(lo);
  }

  // One seed in this process: its loop, then every method's final policy on the development states.
  void run_seed(int64_t seed) const {
    const auto start = std::chrono::steady_clock::now();
    const std::string dir = study_seed_dir(o_.out_dir, seed);
    LoopOptions lo = loop_options(dir);
    lo.seeds = std::vector<int64_t>{seed};
    lo.shared_from = pretrain_run_dir(o_.out_dir);
    run_loop(lo);
    const auto loop_end = std::chrono::steady_clock::now();
    const eval::RolloutEvalOptions dev =
        loop_evaluation_options(c_, c_.study.first_state, c_.study.states_per_task, static_cast<uint64_t>(c_.study.seed));
    for (const std::string& m : methods_) {
      const std::string out = development_result_path(o_.out_dir, seed, m);
      if (fs::exists(out)) continue;
      const MethodSpec& spec = method_spec(m);
      eval::EvalResult r = evaluate_policy_file(final_policy(dir, spec, seed, c_.run.rounds), dev,
                                                "development " + m + " seed " + std::to_string(seed), progress_);
      r.method = m;
      r.training_seed = seed;
      r.round = spec.round0_only ? 0 : c_.run.rounds;
      fs::create_directories(fs::path(out).parent_path());
      write_text_file_atomically(out, json::parse(r.to_json()).dump(2) + "\n");
      log().info("study seed {}: {} {} of {} development trials ({})", seed, m, r.successes, r.trials, out);
    }
    const auto end = std::chrono::steady_clock::now();
    // The timings stay here, out of study.json; `resumed`: they cover this start only.
    const json done = {{"seed", seed},
                       {"resumed", lo.resume},
                       {"loop_s", std::chrono::duration<double>(loop_end - start).count()},
                       {"development_s", std::chrono::duration<double>(end - loop_end).count()}};
    write_text_file_atomically(seed_done_path(o_.out_dir, seed), done.dump(2) + "\n");
    log().info("study seed {} finished in {}", seed, format_duration(std::chrono::duration<double>(end - start).count()));
  }

 private:
  // A loop of the study's stored config (the same text, so the same hash) in `dir`, one
  // process, without videos (the study reads numbers; the videos change none).
  LoopOptions loop_options(const std::string& dir) const {
    LoopOptions lo;
    lo.config_path = (fs::path(o_.out_dir) / "config.toml").string();
    lo.out_dir = dir;
    lo.methods = methods_;
    lo.resume = fs::exists(fs::path(dir) / "config.hash");
    lo.progress = progress_;
    lo.videos = false;
    return lo;
  }

  const StudyOptions& o_;
  LoopConfig c_;
  std::vector<std::string> methods_;
  bool progress_;
};

// The study of the finished seeds, from their development results.
StudyResult collect(const StudyOptions& o, const LoopConfig& c, const std::string& hash,
                    const std::vector<std::string>& methods, const std::vector<int64_t>& seeds,
                    const std::vector<std::pair<size_t, size_t>>& pairs) {
  StudyResult r;
  r.config_hash = hash;
  r.seeds_requested = static_cast<int64_t>(seeds.size());
  r.task_ids = c.sim.task_ids;
  r.states_per_task = c.study.states_per_task;
  r.first_state = c.study.first_state;
  r.eval_seed = c.study.seed;
  for (int64_t s : seeds) {
    if (seed_finished(o.out_dir, s, methods, [](const std::string& p) { return fs::exists(p); })) r.seeds.push_back(s);
  }
  for (const std::string& m : methods) {
    StudyMethod sm;
    sm.name = m;
    sm.display_name = method_spec(m).display_name;
    std::vector<double> rates;
    for (int64_t s : r.seeds) {
      const std::string path = development_result_path(o.out_dir, s, m);
      const eval::EvalResult e = eval::EvalResult::load(path);
      if (sm.trials == 0) sm.trials = e.trials;
      if (e.trials != sm.trials || e.trials == 0) {
        throw Error("holds " + std::to_string(e.trials) + " development trials, the study's others " +
                        std::to_string(sm.trials),
                    {path, "", ""});
      }
      sm.successes.push_back(e.successes);
      rates.push_back(static_cast<double>(e.successes) / static_cast<double>(e.trials));
    }
    if (!rates.empty()) std::tie(sm.mean, sm.se) = mean_se(rates);
    r.methods.push_back(std::move(sm));
  }
  if (!r.seeds.empty()) r.pairs = study_pairs(r.methods, pairs);
  return r;
}

}  // namespace

std::vector<StudyPair> study_pairs(const std::vector<StudyMethod>& methods,
                                   const std::vector<std::pair<size_t, size_t>>& pairs) {
  std::vector<StudyPair> out;
  std::vector<double> sign_p, flip_p;
  for (const auto& [ia, ib] : pairs) {
    const StudyMethod &a = methods.at(ia), &b = methods.at(ib);
    if (a.trials != b.trials || a.successes.size() != b.successes.size()) {
      throw Error("methods " + a.name + " and " + b.name + " were not evaluated on the same trials and seeds");
    }
    StudyPair p;
    p.a = a.name;
    p.b = b.name;
    std::vector<double> sa, sb;  // success counts: the tests see integers, exactly
    for (size_t s = 0; s < a.successes.size(); ++s) {
      p.differences.push_back(static_cast<double>(a.successes[s] - b.successes[s]) / static_cast<double>(a.trials));
      sa.push_back(static_cast<double>(a.successes[s]));
      sb.push_back(static_cast<double>(b.successes[s]));
    }
    std::tie(p.mean, p.se) = mean_se(p.differences);
    const SignTestResult sign = sign_test(sa, sb);
    p.positive = sign.positive;
    p.negative = sign.negative;
    p.ties = sign.ties;
    p.sign_p = sign.p;
    p.sign_flip_p = sign_flip_test_counts(a.successes, b.successes).p;
    sign_p.push_back(p.sign_p);
    flip_p.push_back(p.sign_flip_p);
    out.push_back(std::move(p));
  }
  // Holm over exactly the configured pairs, each test's family on its own.
  const std::vector<double> sign_holm = holm_adjust(sign_p), flip_holm = holm_adjust(flip_p);
  for (size_t i = 0; i < out.size(); ++i) {
    out[i].sign_p_holm = sign_holm[i];
    out[i].sign_flip_p_holm = flip_holm[i];
  }
  return out;
}

std::string study_to_json(const StudyResult& r) {
  json methods = json::array(), pairs = json::array();
  for (const StudyMethod& m : r.methods) {
    methods.push_back({{"method", m.name},
                       {"display_name", m.display_name},
                       {"successes", m.successes},
                       {"trials", m.trials},
                       {"success_rate_mean", json_number(m.mean)},
                       {"success_rate_se", json_number(m.se)}});
  }
  for (const StudyPair& p : r.pairs) {
    json d = json::array();
    for (double v : p.differences) d.push_back(json_number(v));
    pairs.push_back({{"a", p.a},
                     {"b", p.b},
                     {"differences", d},
                     {"mean", json_number(p.mean)},
                     {"se", json_number(p.se)},
                     {"sign_test",
                      {{"positive", p.positive}, {"negative", p.negative}, {"ties_dropped", p.ties},
                       {"p", p.sign_p}, {"p_holm", p.sign_p_holm}}},
                     {"sign_flip", {{"p", p.sign_flip_p}, {"p_holm", p.sign_flip_p_holm}}}});
  }
  const json j = {{"config_hash", r.config_hash},
                  {"seeds", r.seeds},
                  {"seeds_requested", r.seeds_requested},
                  {"development",
                   {{"tasks", r.task_ids},
                    {"states_per_task", r.states_per_task},
                    {"first_state", r.first_state},
                    {"seed", r.eval_seed}}},
                  {"methods", methods},
                  {"pairs", pairs}};
  return j.dump(2) + "\n";
}

StudyResult study_from_json(const std::string& text, const std::string& file) {
  try {
    const json j = json::parse(text);
    StudyResult r;
    r.config_hash = j.at("config_hash").get<std::string>();
    r.seeds = j.at("seeds").get<std::vector<int64_t>>();
    r.seeds_requested = j.at("seeds_requested").get<int64_t>();
    const json& d = j.at("development");
    r.task_ids = d.at("tasks").get<std::vector<int64_t>>();
    r.states_per_task = d.at("states_per_task").get<int64_t>();
    r.first_state = d.at("first_state").get<int64_t>();
    r.eval_seed = d.at("seed").get<int64_t>();
    for (const json& m : j.at("methods")) {
      StudyMethod sm;
      sm.name = m.at("method").get<std::string>();
      sm.display_name = m.at("display_name").get<std::string>();
      sm.successes = m.at("successes").get<std::vector<int64_t>>();
      sm.trials = m.at("trials").get<int64_t>();
      sm.mean = read_number(m.at("success_rate_mean"));
      sm.se = read_number(m.at("success_rate_se"));
      r.methods.push_back(std::move(sm));
    }
    for (const json& p : j.at("pairs")) {
      StudyPair sp;
      sp.a = p.at("a").get<std::string>();
      sp.b = p.at("b").get<std::string>();
      for (const json& v : p.at("differences")) sp.differences.push_back(read_number(v));
      sp.mean = read_number(p.at("mean"));
      sp.se = read_number(p.at("se"));
      const json& s = p.at("sign_test");
      sp.positive = s.at("positive").get<int64_t>();
      sp.negative = s.at("negative").get<int64_t>();
      sp.ties = s.at("ties_dropped").get<int64_t>();
      sp.sign_p = s.at("p").get<double>();
      sp.sign_p_holm = s.at("p_holm").get<double>();
      sp.sign_flip_p = p.at("sign_flip").at("p").get<double>();
      sp.sign_flip_p_holm = p.at("sign_flip").at("p_holm").get<double>();
      r.pairs.push_back(std::move(sp));
    }
    return r;
  } catch (const json::exception& e) {
    throw Error(std::string("not a study.json: ") + e.what(), {file, "", ""});
  }
}

StudyResult run_study(const StudyOptions& options) {
  const std::string text = read_text_file(options.config_path);
  LoopConfig config = LoopConfig::from_string(text, options.config_path);
  const std::vector<std::string> methods = options.methods.empty() ? config.run.methods : options.methods;
  for (const auto& m : methods) check_method(m, "--methods");
  std::vector<int64_t> seeds = options.seeds.empty() ? config.run.seeds : options.seeds;
  std::sort(seeds.begin(), seeds.end());
  seeds.erase(std::unique(seeds.begin(), seeds.end()), seeds.end());
  if (seeds.empty()) throw Error("a study needs at least one training seed", {"", "", "--seeds"});
  try {
    config.validate_study();
  } catch (const Error& e) {
    throw Error(e.message(), {options.config_path, "", e.context().key});
  }
  const std::vector<std::pair<size_t, size_t>> pairs = resolve_pairs(config.study.pairs, methods, options.config_path);
  if (options.out_dir.empty()) throw Error("an output folder is needed", {"", "", "--out"});
  const std::string hash = config_hash(text);
  if (options.finished_only && !fs::exists(fs::path(options.out_dir) / "config.hash")) {
    throw Error("no study in this folder to report", {options.out_dir, "", "--out"});
  }

  const RankSync sync(options.group);
  sync.require_same_options(study_options_text(options, hash, methods, seeds), "study", options.config_path);
  sync.on_root("preparing the study folder", [&] {
    prepare_run_folder(options.out_dir, text, hash, options.resume || options.finished_only, "pace study");
  });
  const ScopedLogFile log_file(sync.writes() ? (fs::path(options.out_dir) / "pace.log").string() : "");
  const int rank = options.group ? options.group->rank() : 0, world = options.group ? options.group->world_size() : 1;
  const StudyRunner runner(options, config, methods, options.progress && sync.writes());
  if (!options.finished_only) {
    log().info("pace study: {} -> {} ({} methods, {} seeds, {} development trials per policy, config {}){}",
               options.config_path, options.out_dir, methods.size(), seeds.size(),
               config.sim.task_ids.size() * config.study.states_per_task, hash,
               world > 1 ? ", " + std::to_string(world) + " ranks" : "");
    sync.on_root("the shared pretraining", [&] { runner.pretrain(); });
    // The unfinished seeds, as rank 0 sees them, in contiguous blocks over the ranks.
    std::vector<int64_t> todo;
    for (int64_t s : seeds) {
      if (!seed_finished(options.out_dir, s, methods, [&](const std::string& p) { return sync.exists(p); })) {
        todo.push_back(s);
      }
    }
    const auto [begin, end] = dist::shard_range(static_cast<int64_t>(todo.size()), rank, world);
    for (int64_t i = begin; i < end; ++i) runner.run_seed(todo[static_cast<size_t>(i)]);
    // However long the others' seeds take; a rank that died is named here.
    sync.wait("the study's seeds");
  }
  StudyResult result;
  sync.on_root("writing " + study_json_path(options.out_dir), [&] {
    result = collect(options, config, hash, methods, seeds, pairs);
    if (!options.finished_only && result.partial()) {
      throw Error("only " + std::to_string(result.seeds.size()) + " of " + std::to_string(seeds.size()) +
                      " seeds finished",
                  {options.out_dir, "", ""});
    }
    write_text_file_atomically(study_json_path(options.out_dir), study_to_json(result));
    log().info("pace study: {} of {} seeds ({})", result.seeds.size(), seeds.size(), study_json_path(options.out_dir));
  });
  return result;
}

}  // namespace pace::loop

#pragma once
// `pace study`: many training seeds of one config, every final policy evaluated on
// development states that nothing in the loop uses ([study], LoopConfig::validate_study), and
// exact paired tests over the seeds. A single 3-seed run moves by several points with float
// rounding alone; the seed is the unit a conclusion about a method is drawn over.
// Torch-free header.
//
// Study folder:
//   RUN/config.toml, RUN/config.hash    the config the study belongs to (--resume checks it)
//   RUN/pace.log                        the study's log
//   RUN/pretrain/                       a `pace loop` run folder of no seeds: the pretrained
//                                       policy and visual encoder, made once (by rank 0)
//   RUN/seed_<s>/                       a `pace loop` run folder of seed s alone, its shared
//                                       pretraining linked from RUN/pretrain (`pace report`
//                                       reads it as any run folder)
//   RUN/seed_<s>/development/<m>.json   method m's final policy on the development states
//                                       (eval::EvalResult)
//   RUN/seed_<s>/seed_done.json         written last: the seed is finished (with its timings)
//   RUN/study.json                      the study (study_to_json): no timings and no paths, so
//                                       two studies of one config compare byte for byte
// Each seed's artefacts are written atomically, so --resume keeps the finished seeds and the
// finished steps of the others, and gives the study.json of an uninterrupted study.
//
// Over ranks (pace launch, torchrun or Slurm variables): rank 0 pretrains while the others
// wait; the unfinished seeds are then split over the ranks in contiguous blocks and each seed's
// loop runs inside its rank alone (one process, not data-parallel: a seed gives the same
// numbers on any rank); every rank waits for the others, which names a rank that died; rank 0
// writes study.json. The folder must be one every rank sees (a shared filesystem).
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace pace::dist {
class ProcessGroup;
}

namespace pace::loop {

struct StudyOptions {
  std::string config_path;
  std::string out_dir;
  std::vector<std::string> methods;  // empty: the config's run.methods
  std::vector<int64_t> seeds;        // empty: the config's run.seeds
  bool resume = false;
  bool progress = true;
  // Runs nothing: the study of the seeds finished so far (study.json says how many of how
  // many). For a study that could not finish; --resume later completes it.
  bool finished_only = false;
  std::shared_ptr<dist::ProcessGroup> group;  // null: one process
};

// One method's development success over the seeds (in seed order).
struct StudyMethod {
  std::string name, display_name;
  std::vector<int64_t> successes;  // per seed, of `trials`
  int64_t trials = 0;              // development trials per seed
  double mean = 0.0, se = 0.0;     // success rate (fraction) over the seeds, SE = sd / sqrt(n)
};

// One configured pair: the per-seed difference a - b of development success rates.
struct StudyPair {
  std::string a, b;
  std::vector<double> differences;  // per seed, success-rate fraction
  double mean = 0.0, se = 0.0;
  int64_t positive = 0, negative = 0, ties = 0;  // exact sign test, ties dropped
  double sign_p = 1.0, sign_p_holm = 1.0;
  double sign_flip_p = 1.0, sign_flip_p_holm = 1.0;  // exact sign-flip over the seeds
};

struct StudyResult {
  std::string config_hash;
  std::vector<int64_t> seeds;         // the seeds the statistics are over, ascending
  int64_t seeds_requested = 0;        // the study's seeds; > seeds.size() for a partial study
  std::vector<int64_t> task_ids;
  int64_t states_per_task = 0, first_state = 0, eval_seed = 0;  // the development trials
  std::vector<StudyMethod> methods;   // in the study's order
  std::vector<StudyPair> pairs;       // Holm over exactly these, per test
  bool partial() const { return static_cast<int64_t>(seeds.size()) < seeds_requested; }
};

// Runs (or resumes) the study and writes RUN/study.json on the writing rank, which returns
// the result (the other ranks an empty one). Bad input (unknown method, no seeds, a pair naming a method outside the
// study, development states that overlap the loop's): one pace::Error before anything is
// written. A fresh study refuses a folder that holds one; --resume refuses another config's.
StudyResult run_study(const StudyOptions& options);

// The statistics of per-seed development results (successes[m][s] of `trials` each): pure,
// for tests and for run_study. `pairs` index into `methods`.
std::vector<StudyPair> study_pairs(const std::vector<StudyMethod>& methods,
                                   const std::vector<std::pair<size_t, size_t>>& pairs);

// study.json: no timings, no paths; keys in a fixed order.
std::string study_to_json(const StudyResult& r);
StudyResult study_from_json(const std::string& text, const std::string& file = "");

// RUN/study.json, RUN/seed_<s>/development/<method>.json, RUN/seed_<s>/seed_done.json.
std::string study_json_path(const std::string& study_dir);
std::string study_seed_dir(const std::string& study_dir, int64_t seed);
std::string development_result_path(const std::string& study_dir, int64_t seed, const std::string& method);
std::string seed_done_path(const std::string& study_dir, int64_t seed);

}  // namespace pace::loop

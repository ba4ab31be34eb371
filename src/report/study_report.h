#pragma once
// The report of a `pace study` folder (loop/study.h), rebuilt from RUN/study.json alone:
// per method the development success rate with its standard error over the seeds; per
// configured pair the per-seed differences, their mean +- SE, the exact sign test (ties
// dropped) and the exact sign-flip test, each with Holm's correction over exactly those
// pairs; a figure of the per-seed differences, one panel per pair. Torch-free.
//
//   loop::StudyResult r = loop::run_study(options);
//   report::write_study_report("runs/study");   // on the writing rank, or rebuilt later
#include <string>

#include "loop/study.h"

namespace pace::report {

// RUN/report.md and RUN/figures/study_differences.png (gnuplot, when installed), atomically,
// from RUN/study.json; returns the report's path.
std::string write_study_report(const std::string& study_dir);

// The per-method and per-pair tables as plain text (what `pace study` prints).
std::string study_table_text(const loop::StudyResult& r);

}  // namespace pace::report

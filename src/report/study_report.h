#pragma once
// The report of a `pace study` folder (loop/study.h), rebuilt from RUN/study.json alone:
// per method the development success rate with its standard error over the seeds; per
// configured pair the per-seed differences, their mean +- SE, the exact sign test (ties
// dropped) and the exact sign-flip test, each with Holm's correction over exactly those
// pairs; a figure of the per-seed differences, one panel per pair. Torch-free.
//
//   loop::StudyResult r = report::run_study_and_report(options, &path);  // pace study
//   report::write_study_report("runs/study");                            // rebuilt
#include <string>

#include "loop/study.h"

namespace pace::report {

// Runs (or resumes) the study and, on the writing rank, writes its report: what `pace study`
// calls. `report_path` (may be null) gets RUN/report.md on the writing rank.
loop::StudyResult run_study_and_report(const loop::StudyOptions& options, std::string* report_path = nullptr);

// RUN/report.md and RUN/figures/study_differences.png (gnuplot, when installed), atomically,
// from RUN/study.json; returns the report's path.
std::string write_study_report(const std::string& study_dir);

// The per-method and per-pair tables as plain text (what `pace study` prints).
std::string study_table_text(const loop::StudyResult& r);

}  // namespace pace::report

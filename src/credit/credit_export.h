#pragma once
// `pace credit export`: a labels file as a per-frame table for the user's own trainer, keyed
// by where every frame came from. One row per frame of the store, in store order:
//
//   source_file, source_demo   the input file and its demo the episode was imported from
//   frame                      the frame's index in that demo (import keeps every frame, in order)
//   episode, episode_index     the store's demo name and its position (LeRobot's episode_index)
//   index                      the row's position in the table (LeRobot's global index)
//   task_id, success, source, round
//   condition                  0 none, 1 positive, 2 negative (eq (13)); credit (eq (10))
//   ...                        every other column of the labels file (cost_target, cost_raw,
//                              cost_hat, phase_pred, progress_pred), in name order
//
// Formats by the output's extension: .csv (header row; NaN as "nan"), .jsonl (one JSON object
// a line; NaN as null), .h5 (the labels' columns under /<source_file>/<source_demo>/, the
// layout of the source files; data/labels_store.h).
//
// Before anything is written every source file is opened (in source_dir, default the store's
// folder) and each demo's frame count compared with the store's: a source that changed since
// the import (a re-released LIBERO set drops no-op frames and failed demos) would make a join
// on its frame indices silently wrong, and is refused naming the file, the demo and both counts.
#include <cstdint>
#include <string>
#include <vector>

namespace pace {

struct CreditExportOptions {
  std::string source_dir;     // folder of the source files; "" = the store's folder
  bool check_sources = true;  // false skips the frame-count check (sources not at hand)
};

struct CreditExportResult {
  int64_t rows = 0;
  int64_t episodes = 0;
  int64_t sources_checked = 0;  // source files opened and compared
  std::vector<std::string> columns;  // of the .csv / .jsonl tables, in order
};

// Writes every path in `outputs` (each atomically; all or none). Bad input (labels that do not
// match the store, an unknown extension, a source file missing or of another length) is a
// pace::Error naming what and where, before anything is written.
CreditExportResult export_credit(const std::string& store_path, const std::string& labels_path,
                                 const std::vector<std::string>& outputs, const CreditExportOptions& options);

}  // namespace pace

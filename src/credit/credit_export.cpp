#include "credit/credit_export.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>

#include "core/atomic_file.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/progress.h"
#include "data/episode_store.h"
#include "data/import.h"
#include "data/labels_store.h"

namespace pace {

namespace {

namespace fs = std::filesystem;

enum class TableFormat { kCsv, kJsonl, kHdf5 };

TableFormat format_of(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  for (auto& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".csv") return TableFormat::kCsv;
  if (ext == ".jsonl") return TableFormat::kJsonl;
  if (ext == ".h5" || ext == ".hdf5") return TableFormat::kHdf5;
  throw Error("unknown table format (by extension: .csv, .jsonl, .h5)", {path, "", "--out"});
}

// Every imported episode's source demo has exactly the store's frame count.
int64_t check_sources(const EpisodeReader& store, const std::string& source_dir) {
  std::map<std::string, std::vector<const EpisodeInfo*>> by_file;
  for (const auto& info : store.episodes()) {
    if (!info.origin_file.empty()) by_file[info.origin_file].push_back(&info);
  }
  for (const auto& [file, episodes] : by_file) {
    const std::string path = source_dir.empty() ? file : (fs::path(source_dir) / file).string();
    if (!fs::exists(path)) {
      throw Error("source file not found (the store's " + episodes.front()->name +
                      " was imported from it): give --source-dir FOLDER where it is, or --no-source-check",
                  {path, "", ""});
    }
    const std::map<std::string, int64_t> counts = source_frame_counts(path);
    for (const EpisodeInfo* info : episodes) {
      auto it = counts.find(info->origin_demo);
      if (it == counts.end()) {
        throw Error("no such demo, yet the store's " + info->name +
                        " was imported from it: not the file that was imported",
                    {path, info->origin_demo, ""});
      }
      if (it->second != info->num_samples) {
        throw Error("has " + std::to_string(it->second) + " frames but the store's " + info->name +
                        " (imported from it) has " + std::to_string(info->num_samples) +
                        ": the source changed since the import (re-released LIBERO sets drop no-op frames and failed "
                        "demos), so its frame indices would not match the labels",
                    {path, info->origin_demo, ""});
      }
    }
  }
  return static_cast<int64_t>(by_file.size());
}

std::string float_text(double v) {
  if (!std::isfinite(v)) return "nan";
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.9g", v);  // round-trips a float32
  return buffer;
}

}  // namespace

CreditExportResult export_credit(const std::string& store_path, const std::string& labels_path,
                                 const std::vector<std::string>& outputs, const CreditExportOptions& options) {
  if (outputs.empty()) throw Error("needs at least one --out FILE (.csv, .jsonl or .h5)", {"", "", "--out"});
  std::set<std::string> seen_outputs;
  for (const auto& out : outputs) {
    format_of(out);
    if (!seen_outputs.insert(out).second) throw Error("given twice", {out, "", "--out"});
    for (const auto& input : {store_path, labels_path}) {
      if (fs::exists(out) && fs::exists(input) && fs::equivalent(out, input)) {
        throw Error("would overwrite an input", {out, "", "--out"});
      }
    }
  }
  EpisodeReader store(store_path);
  const LabelsFile labels = read_labels(labels_path);
  check_labels_match(labels, labels_path, store);
  CreditExportResult result;
  if (options.check_sources) {
    // "" is the current folder (messages then name the file as the user would).
    const std::string dir =
        !options.source_dir.empty() ? options.source_dir : fs::path(store_path).parent_path().string();
    result.sources_checked = check_sources(store, dir);
  }

  // Columns: where the frame is from, then the episode's facts, then the labels.
  result.columns = {"source_file", "source_demo", "frame",  "episode", "episode_index", "index",
                    "task_id",     "success",     "source", "round",   "condition",     "credit"};
  std::vector<std::string> float_columns, int_columns;  // label columns after condition and credit
  if (!store.episodes().empty()) {
    const EpisodeLabels& first = labels.episodes.at(store.episodes().front().name);
    if (!first.ints.count("condition") || !first.floats.count("credit")) {
      throw Error("has no condition and credit columns: not a credit labels file (`pace credit label` writes one)",
                  {labels_path, store.episodes().front().name, ""});
    }
    for (const auto& [key, column] : first.floats) {
      if (key != "credit") float_columns.push_back(key);
    }
    for (const auto& [key, column] : first.ints) {
      if (key != "condition") int_columns.push_back(key);
    }
  }
  // Columns in name order whatever their type.
  std::vector<std::pair<std::string, bool>> extra;  // name, is_float
  for (const auto& k : float_columns) extra.emplace_back(k, true);
  for (const auto& k : int_columns) extra.emplace_back(k, false);
  std::sort(extra.begin(), extra.end());
  for (const auto& [k, is_float] : extra) result.columns.push_back(k);

  bool want_csv = false, want_jsonl = false;
  for (const auto& out : outputs) {
    want_csv = want_csv || format_of(out) == TableFormat::kCsv;
    want_jsonl = want_jsonl || format_of(out) == TableFormat::kJsonl;
  }
  std::string csv, jsonl;
  if (want_csv) {
    for (size_t c = 0; c < result.columns.size(); ++c) csv += (c ? "," : "") + csv_cell(result.columns[c]);
    csv += "\n";
  }
  ProgressBar progress("export", static_cast<int64_t>(store.episodes().size()));
  int64_t episode_index = 0;
  for (const auto& info : store.episodes()) {
    const EpisodeLabels& columns = labels.episodes.at(info.name);
    for (const auto& [k, is_float] : extra) {
      if (is_float ? !columns.floats.count(k) : !columns.ints.count(k)) {
        throw Error("lacks the column the first episode has", {labels_path, info.name, k});
      }
    }
    const std::vector<int16_t>* condition = &columns.ints.at("condition");
    const std::vector<float>* credit = &columns.floats.at("credit");
    // The cells that are the same on every frame of the episode.
    std::string csv_head, csv_mid, json_head, json_mid;
    csv_head = csv_cell(info.origin_file) + "," + csv_cell(info.origin_demo) + ",";
    csv_mid = "," + csv_cell(info.name) + "," + std::to_string(episode_index) + ",";
    const std::string facts = std::to_string(info.task_id) + "," + (info.success ? "1" : "0") + "," +
                              source_name(info.source) + "," + std::to_string(info.round);
    json_head = "{\"source_file\":" + nlohmann::json(info.origin_file).dump() +
                ",\"source_demo\":" + nlohmann::json(info.origin_demo).dump() + ",\"frame\":";
    json_mid = ",\"episode\":" + nlohmann::json(info.name).dump() +
               ",\"episode_index\":" + std::to_string(episode_index) + ",\"index\":";
    const std::string json_facts = ",\"task_id\":" + std::to_string(info.task_id) +
                                   ",\"success\":" + (info.success ? "true" : "false") + ",\"source\":\"" +
                                   source_name(info.source) + "\",\"round\":" + std::to_string(info.round);
    for (int64_t t = 0; t < info.num_samples; ++t) {
      const size_t i = static_cast<size_t>(t);
      const std::string index = std::to_string(result.rows);
      if (want_csv) {
        csv += csv_head + std::to_string(t) + csv_mid + index + "," + facts + "," + std::to_string((*condition)[i]) +
               "," + float_text((*credit)[i]);
        for (const auto& [k, is_float] : extra) {
          csv += ",";
          csv += is_float ? float_text(columns.floats.at(k)[i]) : std::to_string(columns.ints.at(k)[i]);
        }
        csv += "\n";
      }
      if (want_jsonl) {
        jsonl += json_head + std::to_string(t) + json_mid + index + json_facts +
                 ",\"condition\":" + std::to_string((*condition)[i]) + ",\"credit\":";
        auto jsonl_number = [](double v) { return std::isfinite(v) ? float_text(v) : std::string("null"); };
        jsonl += jsonl_number((*credit)[i]);
        for (const auto& [k, is_float] : extra) {
          jsonl += "," + nlohmann::json(k).dump() + ":";
          jsonl += is_float ? jsonl_number(columns.floats.at(k)[i]) : std::to_string(columns.ints.at(k)[i]);
        }
        jsonl += "}\n";
      }
      result.rows += 1;
    }
    episode_index += 1;
    progress.advance();
  }
  progress.finish();
  result.episodes = episode_index;

  // Every table to its temporary name first; the renames only once all are written.
  std::vector<std::unique_ptr<AtomicFile>> pending;
  for (const auto& out : outputs) {
    const TableFormat format = format_of(out);
    if (format == TableFormat::kHdf5) continue;
    pending.push_back(std::make_unique<AtomicFile>(out));
    pending.back()->write_all(format == TableFormat::kCsv ? csv : jsonl, "the credit table");
  }
  for (const auto& out : outputs) {
    if (format_of(out) == TableFormat::kHdf5) write_labels_by_origin(out, labels, store);
  }
  for (auto& file : pending) file->commit();
  return result;
}

}  // namespace pace

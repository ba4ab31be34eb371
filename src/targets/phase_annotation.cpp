#include "targets/phase_annotation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/atomic_file.h"
#include "core/csv.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "targets/phase_progress.h"

namespace pace {

namespace {

int64_t parse_int_cell(const std::string& cell, const ErrorContext& where, const std::string& what) {
  size_t used = 0;
  long long value = 0;
  try {
    value = std::stoll(cell, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (cell.empty() || used != cell.size()) throw Error(what + " '" + cell + "' is not an integer", where);
  return value;
}

double parse_progress_cell(const std::string& cell, const ErrorContext& where) {
  size_t used = 0;
  double value = 0.0;
  try {
    value = std::stod(cell, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != cell.size() || !std::isfinite(value)) throw Error("final_progress '" + cell + "' is not a number", where);
  if (value < 0.0 || value > 1.0) throw Error("final_progress " + cell + " is not in [0, 1]", where);
  return value;
}

// One boundary as read, before grouping by episode.
struct RawBoundary {
  std::string episode;
  int64_t phase = 0;
  int64_t first_frame = 0;
  std::optional<double> final_progress;
  std::string row;
};

// Groups by episode (order of first appearance) and checks that phases are 0, 1, 2, ...,
// each once, with increasing first frames, and that final_progress sits on the last phase.
PhaseAnnotations group_boundaries(const std::vector<RawBoundary>& raw, const std::string& file) {
  std::vector<std::string> order;
  std::map<std::string, std::vector<const RawBoundary*>> by_episode;
  for (const auto& b : raw) {
    if (!by_episode.count(b.episode)) order.push_back(b.episode);
    by_episode[b.episode].push_back(&b);
  }
  PhaseAnnotations out;
  for (const auto& name : order) {
    auto rows = by_episode[name];
    std::stable_sort(rows.begin(), rows.end(),
                     [](const RawBoundary* a, const RawBoundary* b) { return a->phase < b->phase; });
    EpisodeBoundaries e;
    e.episode = name;
    for (size_t k = 0; k < rows.size(); ++k) {
      const RawBoundary& b = *rows[k];
      const ErrorContext where{file, name, b.row};
      if (b.phase < 0) throw Error("phase " + std::to_string(b.phase) + " is negative", where);
      if (b.phase != static_cast<int64_t>(k)) {
        if (b.phase < static_cast<int64_t>(k))
          throw Error("phase " + std::to_string(b.phase) + " is given twice", where);
        throw Error("phase " + std::to_string(b.phase) + " without phase " + std::to_string(k) +
                        " (phases are numbered 0, 1, 2, ...)",
                    where);
      }
      if (b.first_frame < 0) throw Error("first_frame " + std::to_string(b.first_frame) + " is negative", where);
      if (k > 0 && b.first_frame <= e.first_frames.back()) {
        throw Error("phase " + std::to_string(k) + " starts at frame " + std::to_string(b.first_frame) +
                        ", not after phase " + std::to_string(k - 1) + " (frame " +
                        std::to_string(e.first_frames.back()) + ", " + e.rows.back() + "): boundaries out of order",
                    where);
      }
      if (b.final_progress && k + 1 != rows.size()) {
        throw Error("final_progress belongs on the episode's last phase (" + std::to_string(rows.size() - 1) +
                        "), not phase " + std::to_string(k),
                    where);
      }
      e.first_frames.push_back(b.first_frame);
      e.rows.push_back(b.row);
      if (b.final_progress) e.final_progress = b.final_progress;
    }
    out.episodes.push_back(std::move(e));
  }
  return out;
}

std::string extension_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const auto dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string ext = path.substr(dot + 1);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

std::string format_progress(double p) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.6g", p);
  return buffer;
}

}  // namespace

PhaseAnnotations parse_phase_annotations_csv(const std::string& text, const std::string& file) {
  std::map<std::string, size_t> column;
  std::vector<RawBoundary> raw;
  for (const CsvRow& line : csv_rows(text)) {
    const std::string& row = line.row;
    const std::vector<std::string>& cells = line.cells;
    if (column.empty()) {
      for (size_t i = 0; i < cells.size(); ++i) {
        const std::string& name = cells[i];
        if (name != "episode" && name != "phase" && name != "first_frame" && name != "final_progress") {
          throw Error("unknown column '" + name + "' (expected episode,phase,first_frame[,final_progress])",
                      {file, "", row});
        }
        if (!column.emplace(name, i).second) throw Error("column '" + name + "' given twice", {file, "", row});
      }
      for (const char* required : {"episode", "phase", "first_frame"}) {
        if (!column.count(required)) {
          throw Error(std::string("header lacks column '") + required +
                          "' (expected episode,phase,first_frame[,final_progress])",
                      {file, "", row});
        }
      }
      continue;
    }
    if (cells.size() != column.size()) {
      throw Error("has " + std::to_string(cells.size()) + " cells, the header " + std::to_string(column.size()),
                  {file, cells.empty() ? "" : cells[0], row});
    }
    RawBoundary b;
    b.episode = cells[column["episode"]];
    b.row = row;
    const ErrorContext where{file, b.episode, row};
    if (b.episode.empty()) throw Error("empty episode name", where);
    b.phase = parse_int_cell(cells[column["phase"]], where, "phase");
    b.first_frame = parse_int_cell(cells[column["first_frame"]], where, "first_frame");
    if (column.count("final_progress") && !cells[column["final_progress"]].empty()) {
      b.final_progress = parse_progress_cell(cells[column["final_progress"]], where);
    }
    raw.push_back(std::move(b));
  }
  if (column.empty())
    throw Error("no header line (expected episode,phase,first_frame[,final_progress])", {file, "", ""});
  return group_boundaries(raw, file);
}

PhaseAnnotations parse_phase_annotations_json(const std::string& text, const std::string& file) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const std::exception& e) {
    throw Error(std::string("invalid JSON: ") + e.what(), {file, "", ""});
  }
  if (!j.is_object() || !j.contains("episodes") || !j["episodes"].is_array()) {
    throw Error("expected an object with an array \"episodes\"", {file, "", ""});
  }
  for (const auto& [key, value] : j.items()) {
    if (key != "episodes") throw Error("unknown key", {file, "", key});
  }
  std::vector<RawBoundary> raw;
  std::set<std::string> seen;
  for (size_t i = 0; i < j["episodes"].size(); ++i) {
    const auto& e = j["episodes"][i];
    const std::string at = "episodes[" + std::to_string(i) + "]";
    if (!e.is_object() || !e.contains("episode") || !e["episode"].is_string()) {
      throw Error("expected an object with a string \"episode\"", {file, "", at});
    }
    const std::string name = e["episode"].get<std::string>();
    if (name.empty()) throw Error("empty episode name", {file, "", at});
    if (!seen.insert(name).second) throw Error("episode listed twice", {file, name, at});
    for (const auto& [key, value] : e.items()) {
      if (key != "episode" && key != "first_frames" && key != "final_progress") {
        throw Error("unknown key '" + key + "'", {file, name, at});
      }
    }
    if (!e.contains("first_frames") || !e["first_frames"].is_array() || e["first_frames"].empty()) {
      throw Error("needs a non-empty array \"first_frames\"", {file, name, at});
    }
    const auto& frames = e["first_frames"];
    for (size_t k = 0; k < frames.size(); ++k) {
      RawBoundary b;
      b.episode = name;
      b.phase = static_cast<int64_t>(k);
      b.row = at + ".first_frames[" + std::to_string(k) + "]";
      if (!frames[k].is_number_integer()) throw Error("is not an integer", {file, name, b.row});
      b.first_frame = frames[k].get<int64_t>();
      raw.push_back(std::move(b));
    }
    if (e.contains("final_progress") && !e["final_progress"].is_null()) {
      const ErrorContext where{file, name, at + ".final_progress"};
      if (!e["final_progress"].is_number()) throw Error("is not a number", where);
      const double p = e["final_progress"].get<double>();
      if (!(p >= 0.0 && p <= 1.0)) throw Error("final_progress " + format_progress(p) + " is not in [0, 1]", where);
      raw.back().final_progress = p;
    }
  }
  return group_boundaries(raw, file);
}

PhaseAnnotations read_phase_annotations(const std::string& path) {
  const std::string ext = extension_of(path);
  if (ext != "csv" && ext != "json") throw Error("boundaries file must end in .csv or .json", {path, "", ""});
  const std::string text = read_text_file(path);
  return ext == "csv" ? parse_phase_annotations_csv(text, path) : parse_phase_annotations_json(text, path);
}

std::string phase_annotations_to_csv(const PhaseAnnotations& annotations) {
  std::string out = "episode,phase,first_frame,final_progress\n";
  for (const auto& e : annotations.episodes) {
    for (size_t k = 0; k < e.first_frames.size(); ++k) {
      out += e.episode + "," + std::to_string(k) + "," + std::to_string(e.first_frames[k]) + ",";
      if (k + 1 == e.first_frames.size() && e.final_progress) out += format_progress(*e.final_progress);
      out += "\n";
    }
  }
  return out;
}

std::string phase_annotations_to_json(const PhaseAnnotations& annotations) {
  nlohmann::json j;
  j["episodes"] = nlohmann::json::array();
  for (const auto& e : annotations.episodes) {
    nlohmann::json item{{"episode", e.episode}, {"first_frames", e.first_frames}};
    if (e.final_progress) item["final_progress"] = *e.final_progress;
    j["episodes"].push_back(item);
  }
  return j.dump(1) + "\n";
}

void write_phase_annotations(const std::string& path, const PhaseAnnotations& annotations) {
  const std::string ext = extension_of(path);
  if (ext != "csv" && ext != "json") throw Error("boundaries file must end in .csv or .json", {path, "", ""});
  write_text_file_atomically(
      path, ext == "csv" ? phase_annotations_to_csv(annotations) : phase_annotations_to_json(annotations));
}

EpisodePhaseLabels phase_labels_from_boundaries(const EpisodeBoundaries& boundaries, int64_t num_frames, bool success,
                                                const std::vector<float>& progress_external) {
  EpisodePhaseLabels labels;
  labels.phase.assign(static_cast<size_t>(num_frames), -1);
  const auto& first = boundaries.first_frames;
  for (size_t k = 0; k < first.size(); ++k) {
    const int64_t end = k + 1 < first.size() ? first[k + 1] : num_frames;
    for (int64_t t = first[k]; t < std::min(end, num_frames); ++t)
      labels.phase[static_cast<size_t>(t)] = static_cast<int16_t>(k);
  }
  labels.progress = progress_labels(labels.phase, success, progress_external);
  if (!success && boundaries.final_progress && !first.empty() && first.back() < num_frames) {
    // The reviewed estimate of how far the unfinished phase got, spread over its frames as
    // elapsed time: the same shape a completed phase has, scaled to where it stopped.
    const int64_t start = first.back();
    const double n = static_cast<double>(num_frames - start);
    for (int64_t t = start; t < num_frames; ++t) {
      labels.progress[static_cast<size_t>(t)] = static_cast<float>(*boundaries.final_progress * (t - start + 1) / n);
    }
  }
  return labels;
}

std::vector<int64_t> first_frames_from_phase(const std::vector<int16_t>& phase) {
  std::vector<int64_t> first;
  for (size_t t = 0; t < phase.size(); ++t) {
    if (phase[t] < 0) {
      if (!first.empty()) return {};  // unknown after a known phase: not a plain sequence
      continue;
    }
    if (first.empty() || phase[t] != phase[t - 1]) {
      if (phase[t] != static_cast<int16_t>(first.size())) return {};
      first.push_back(static_cast<int64_t>(t));
    }
  }
  return first;
}

namespace {

// The store's episodes under every name a boundaries file may use.
std::map<std::string, const EpisodeInfo*> episodes_by_any_name(const EpisodeReader& store) {
  std::map<std::string, const EpisodeInfo*> by_name;
  for (const auto& info : store.episodes()) {
    by_name[info.name] = &info;
    if (!info.origin_file.empty()) by_name[info.origin_file + ":" + info.origin_demo] = &info;
  }
  return by_name;
}

Error no_such_episode(const EpisodeReader& store, const std::string& annotations_file, const std::string& name,
                      const std::string& row) {
  std::string names;
  const auto& episodes = store.episodes();
  if (!episodes.empty()) {
    names = episodes.front().name + (episodes.size() > 1 ? ".." + episodes.back().name : "");
    const auto& first = episodes.front();
    if (!first.origin_file.empty()) names += ", or as imported, e.g. " + first.origin_file + ":" + first.origin_demo;
  }
  return Error("no such episode in " + store.path() + " (its names: " + (names.empty() ? "none" : names) +
                   "; `pace data inspect " + store.path() + " --episodes` lists them)",
               {annotations_file, name, row});
}

}  // namespace

PhaseAnnotations resolve_episode_names(const EpisodeReader& store, PhaseAnnotations annotations,
                                       const std::string& annotations_file) {
  const auto by_name = episodes_by_any_name(store);
  std::map<std::string, const EpisodeBoundaries*> seen;  // store name -> first entry naming it
  for (auto& e : annotations.episodes) {
    const std::string first_row = e.rows.empty() ? "" : e.rows.front();
    auto it = by_name.find(e.episode);
    if (it == by_name.end()) throw no_such_episode(store, annotations_file, e.episode, first_row);
    auto [previous, inserted] = seen.emplace(it->second->name, &e);
    if (!inserted) {
      throw Error("is " + it->second->name + ", already annotated as " + previous->second->episode + " (" +
                      (previous->second->rows.empty() ? "" : previous->second->rows.front()) + ")",
                  {annotations_file, e.episode, first_row});
    }
    e.episode = it->second->name;
  }
  return annotations;
}

std::map<int64_t, int64_t> check_phase_annotations(const EpisodeReader& store, const PhaseAnnotations& annotations,
                                                   const std::string& annotations_file) {
  const auto by_name = episodes_by_any_name(store);
  // Two names for one episode would be two annotations of it.
  resolve_episode_names(store, annotations, annotations_file);
  // Per task: the phase count of successful episodes (which must agree) and the largest of
  // failures (which may stop in any phase).
  struct TaskCount {
    int64_t success_phases = 0;
    std::string success_episode, success_row;
    int64_t failure_phases = 0;
    std::string failure_episode, failure_row;
  };
  std::map<int64_t, TaskCount> counts;
  for (const auto& e : annotations.episodes) {
    auto it = by_name.find(e.episode);
    const std::string first_row = e.rows.empty() ? "" : e.rows.front();
    if (it == by_name.end()) throw no_such_episode(store, annotations_file, e.episode, first_row);
    const EpisodeInfo& info = *it->second;
    for (size_t k = 0; k < e.first_frames.size(); ++k) {
      if (e.first_frames[k] >= info.num_samples) {
        throw Error("phase " + std::to_string(k) + " starts at frame " + std::to_string(e.first_frames[k]) +
                        ", past the end of the episode (" + std::to_string(info.num_samples) + " frames)",
                    {annotations_file, e.episode, e.rows[k]});
      }
    }
    if (e.final_progress && info.success) {
      throw Error("final_progress is only for a failed episode's unfinished last phase; this episode succeeded",
                  {annotations_file, e.episode, e.where()});
    }
    const int64_t phases = static_cast<int64_t>(e.first_frames.size());
    TaskCount& c = counts[info.task_id];
    if (info.success) {
      if (c.success_phases == 0) {
        c.success_phases = phases;
        c.success_episode = e.episode;
        c.success_row = e.where();
      } else if (phases != c.success_phases) {
        throw Error("task '" + info.task_name + "' has " + std::to_string(c.success_phases) + " phases in " +
                        c.success_episode + " (" + c.success_row + ") but " + std::to_string(phases) +
                        " here: successful episodes of a task must agree on the number of phases",
                    {annotations_file, e.episode, e.where()});
      }
    } else if (phases > c.failure_phases) {
      c.failure_phases = phases;
      c.failure_episode = e.episode;
      c.failure_row = e.where();
    }
  }
  std::map<int64_t, int64_t> task_phases;
  for (const auto& [task, c] : counts) {
    if (c.success_phases > 0 && c.failure_phases > c.success_phases) {
      throw Error("a failed episode marks " + std::to_string(c.failure_phases) + " phases, more than the " +
                      std::to_string(c.success_phases) + " of the task's successful episodes (" + c.success_episode +
                      ")",
                  {annotations_file, c.failure_episode, c.failure_row});
    }
    int64_t k = c.success_phases > 0 ? c.success_phases : c.failure_phases;
    if (c.success_phases == 0) {
      // Only failures annotated: the store's own phase count, when it has one, may be larger.
      for (const auto& info : store.episodes()) {
        if (info.task_id == task) k = std::max(k, info.num_phases);
      }
    }
    task_phases[task] = k;
  }
  return task_phases;
}

AnnotateResult annotate_store(const std::string& store_path, const PhaseAnnotations& annotations,
                              const std::string& annotations_file, const std::string& out_path) {
  AnnotateResult result;
  EpisodeReader reader(store_path);
  const PhaseAnnotations resolved = resolve_episode_names(reader, annotations, annotations_file);
  std::map<std::string, const EpisodeBoundaries*> by_name;
  for (const auto& e : resolved.episodes) by_name[e.episode] = &e;
  result.task_phases = check_phase_annotations(reader, resolved, annotations_file);
  // Every episode is read once and written once: a store larger than memory is fine.
  EpisodeWriter writer = EpisodeWriter::create(out_path, reader.dataset_info().env_args);
  std::map<std::string, std::string> renamed;
  for (const auto& info : reader.episodes()) {
    Episode episode = reader.read(info.name);
    auto annotated = by_name.find(info.name);
    auto task = result.task_phases.find(info.task_id);
    if (annotated != by_name.end()) {
      EpisodePhaseLabels labels = phase_labels_from_boundaries(*annotated->second, episode.length(),
                                                               episode.info.success, episode.progress_external);
      episode.phase = std::move(labels.phase);
      episode.progress = std::move(labels.progress);
      result.episodes_annotated += 1;
    }
    if (task != result.task_phases.end()) {
      for (size_t t = 0; t < episode.phase.size(); ++t) {
        if (episode.phase[t] >= task->second) {
          throw Error("keeps its stored phase " + std::to_string(episode.phase[t]) + " at frame " + std::to_string(t) +
                          ", but the annotated task '" + info.task_name + "' has " + std::to_string(task->second) +
                          " phases (annotate this episode too)",
                      {store_path, info.name, "phase"});
        }
      }
      episode.info.num_phases = task->second;
    }
    renamed[info.name] = writer.add(episode);
    result.episodes_total += 1;
  }
  for (const auto& [mask_name, members] : reader.dataset_info().masks) {
    std::vector<std::string> mapped;
    for (const auto& m : members) {
      auto it = renamed.find(m);
      if (it != renamed.end()) mapped.push_back(it->second);
    }
    writer.set_mask(mask_name, mapped);
  }
  for (const auto& [from, to] : renamed) {
    if (from != to) {
      // The writer numbers demos densely; a store with gaps would silently change names that
      // the user's boundaries (and later labels) refer to.
      throw Error("would be stored as " + to + ": annotate works on stores whose demos are demo_0..demo_N-1",
                  {store_path, from, ""});
    }
  }
  writer.commit();
  return result;
}

}  // namespace pace

#include "data/import.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <sstream>

#include "core/atomic_file.h"
#include "core/csv.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "data/hdf5_guard.h"
#include "data/hdf5_io.h"

namespace pace {

ImportFormat parse_import_format(const std::string& name) {
  if (name == "libero") return ImportFormat::kLibero;
  if (name == "robomimic") return ImportFormat::kRobomimic;
  throw Error("unknown import format '" + name + "' (libero, robomimic)", {"", "", "--format"});
}

namespace {

// Concatenates [T, a] + [T, b] + ... along the feature axis.
NdArray<float> concat_features(const std::vector<const NdArray<float>*>& parts) {
  NdArray<float> out;
  if (parts.empty()) return out;
  const int64_t T = parts.front()->rows();
  int64_t width = 0;
  for (const auto* p : parts) width += p->row_size();
  out = NdArray<float>({T, width});
  for (int64_t t = 0; t < T; ++t) {
    float* dst = out.row(t);
    for (const auto* p : parts) dst = std::copy(p->row(t), p->row(t) + p->row_size(), dst);
  }
  return out;
}

std::vector<std::string> sorted_demo_names(const H5::Group& data) {
  std::vector<std::string> names;
  for (const auto& n : hdf5::child_names(data)) {
    if (data.childObjType(n) == H5O_TYPE_GROUP) names.push_back(n);
  }
  std::stable_sort(names.begin(), names.end(), [](const std::string& a, const std::string& b) {
    auto index = [](const std::string& s) {
      auto pos = s.find_last_of('_');
      try {
        return pos == std::string::npos ? -1LL : std::stoll(s.substr(pos + 1));
      } catch (...) {
        return -1LL;
      }
    };
    return index(a) < index(b) || (index(a) == index(b) && a < b);
  });
  return names;
}

struct RawDemo {
  std::map<std::string, NdArray<float>> floats;
  std::map<std::string, NdArray<uint8_t>> images;
  NdArray<float> actions;
  int64_t num_samples = 0;
};

RawDemo read_raw_demo(const H5::Group& demo, const std::string& path, const std::string& name) {
  RawDemo raw;
  ErrorContext where{path, name, ""};
  if (!hdf5::has_child(demo, "actions")) throw Error("missing dataset", {path, name, "actions"});
  raw.actions = hdf5::read_float_array(demo, "actions");
  raw.num_samples = hdf5::read_int_attr(demo, "num_samples").value_or(raw.actions.rows());
  if (!hdf5::has_child(demo, "obs")) throw Error("missing group", {path, name, "obs"});
  H5::Group obs = demo.openGroup("obs");
  for (const auto& key : hdf5::child_names(obs)) {
    if (obs.childObjType(key) != H5O_TYPE_DATASET) continue;
    H5::DataSet dataset = obs.openDataSet(key);
    auto shape = hdf5::dataset_shape(dataset);
    bool is_image = dataset.getTypeClass() == H5T_INTEGER && dataset.getDataType().getSize() == 1 && shape.size() == 4;
    if (is_image) {
      raw.images[key] = hdf5::read_u8_array(obs, key);
    } else {
      NdArray<float> a = hdf5::read_float_array(obs, key);
      if (a.shape.size() == 1) a.shape.push_back(1);  // [T] -> [T,1]
      raw.floats[key] = std::move(a);
    }
  }
  return raw;
}

const NdArray<float>& require(const RawDemo& raw, const std::string& key, const std::string& path,
                              const std::string& name) {
  auto it = raw.floats.find(key);
  if (it == raw.floats.end()) throw Error("missing dataset", {path, name, "obs/" + key});
  return it->second;
}

std::string basename_without_extension(const std::string& path) {
  std::filesystem::path p(path);
  std::string stem = p.stem().string();
  return stem;
}

}  // namespace

namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

bool parse_success_cell(const std::string& cell, const ErrorContext& where) {
  const std::string v = lower(cell);
  if (v == "1" || v == "true" || v == "success") return true;
  if (v == "0" || v == "false" || v == "failure") return false;
  throw Error("success '" + cell + "' is not 1/0, true/false or success/failure", where);
}

void add_outcome(std::map<std::string, EpisodeOutcome>& out, const std::string& episode, bool success,
                 const std::string& row, const std::string& path) {
  if (episode.empty()) throw Error("empty episode name", {path, "", row});
  auto [it, inserted] = out.emplace(episode, EpisodeOutcome{success, row});
  if (!inserted) throw Error("given twice (first at " + it->second.row + ")", {path, episode, row});
}

// The file's own record of a rollout's outcome: the `success` attribute, else sparse rewards.
struct RecordedOutcome {
  bool success = false;
  bool from_rewards = false;
};
std::optional<RecordedOutcome> recorded_outcome(const H5::Group& demo, int64_t frames, bool rewards_allowed) {
  if (auto attr = hdf5::read_int_attr(demo, "success")) return RecordedOutcome{*attr != 0, false};
  if (!rewards_allowed || !hdf5::has_child(demo, "rewards")) return std::nullopt;
  NdArray<float> rewards = hdf5::read_float_array(demo, "rewards");
  if (static_cast<int64_t>(rewards.values.size()) != frames || rewards.values.empty()) return std::nullopt;
  // Only a sparse 0/1 reward is an outcome; a shaped reward says nothing we may read as one.
  for (float r : rewards.values) {
    if (r != 0.0f && r != 1.0f) return std::nullopt;
  }
  return RecordedOutcome{rewards.values.back() == 1.0f, true};
}

// What all input files of one import share: task ids, env_args, masks, origins, outcomes.
struct ImportState {
  std::map<std::string, int64_t> task_ids;  // task name -> id, in order of first appearance
  std::set<std::string> tasks_now;          // tasks of the episodes imported by this call
  nlohmann::json env_args_all = nlohmann::json::object();
  bool env_args_kept = false;  // an appended store whose env_args is not ours to merge
  std::map<std::string, std::vector<std::string>> masks;
  std::map<std::string, std::string> origins;  // FILE:DEMO -> store name
  std::map<std::string, EpisodeOutcome> outcomes;
  std::set<std::string> outcomes_used;
  std::map<std::string, std::vector<std::string>> files_of_demo;  // demo name -> input files holding it
};

std::string origin_key(const std::string& file, const std::string& demo) { return file + ":" + demo; }

// The outcomes file's word on one episode, if any (FILE:DEMO first, then the bare DEMO).
std::optional<bool> outcome_from_file(ImportState& state, const ImportOptions& options, const std::string& file,
                                      const std::string& demo) {
  auto it = state.outcomes.find(origin_key(file, demo));
  if (it == state.outcomes.end()) {
    it = state.outcomes.find(demo);
    if (it != state.outcomes.end() && state.files_of_demo[demo].size() > 1) {
      std::string files;
      for (const auto& f : state.files_of_demo[demo]) files += (files.empty() ? "" : ", ") + f;
      throw Error("names " + demo + ", which is in several input files (" + files + "): write FILE:" + demo,
                  {options.outcomes_path, demo, it->second.row});
    }
  }
  if (it == state.outcomes.end()) return std::nullopt;
  state.outcomes_used.insert(it->first);
  return it->second.success;
}

void check_format(const H5::Group& data, const std::string& path, ImportFormat format) {
  const bool has_problem_info = hdf5::has_attr(data, "problem_info");
  if (format == ImportFormat::kLibero && !has_problem_info) {
    throw Error("missing attribute: not a LIBERO file (a robomimic file has no problem_info: --format robomimic)",
                {path, "data", "problem_info"});
  }
  if (format == ImportFormat::kRobomimic && has_problem_info) {
    throw Error("this is a LIBERO file (data has problem_info, its language instruction): import it with --format libero",
                {path, "data", "problem_info"});
  }
}

// One input file's demos into the writer.
void import_one_file(const std::string& path, const ImportOptions& options, EpisodeWriter& writer, ImportState& state,
                     ImportResult& result) {
  hdf5::ReadingFile reading(path);
  H5::H5File file = hdf5::open_read(path);
  if (!hdf5::has_child(file, "data")) throw Error("missing group", {path, "", "data"});
  H5::Group data = file.openGroup("data");
  check_format(data, path, options.format);
  const std::string file_name = std::filesystem::path(path).filename().string();
  std::string env_args = hdf5::read_string_attr(data, "env_args").value_or("{}");
  std::string task_name;
  std::string instruction;
  if (options.format == ImportFormat::kLibero) {
    auto problem_info = hdf5::read_string_attr(data, "problem_info");
    try {
      instruction = nlohmann::json::parse(problem_info.value_or("")).at("language_instruction").get<std::string>();
    } catch (const std::exception& e) {
      throw Error(std::string("invalid problem_info JSON: ") + e.what(), {path, "data", "problem_info"});
    }
    auto bddl = hdf5::read_string_attr(data, "bddl_file_name");
    task_name = bddl ? basename_without_extension(*bddl) : basename_without_extension(path);
  } else {
    try {
      auto j = nlohmann::json::parse(env_args);
      task_name = j.value("env_name", basename_without_extension(path));
    } catch (const std::exception&) {
      task_name = basename_without_extension(path);
    }
    instruction = task_name;
  }
  if (!state.task_ids.count(task_name)) state.task_ids[task_name] = static_cast<int64_t>(state.task_ids.size());
  state.tasks_now.insert(task_name);
  if (!state.env_args_kept) {
    try {
      state.env_args_all[task_name] = nlohmann::json::parse(env_args);
    } catch (const std::exception&) {
      state.env_args_all[task_name] = env_args;
    }
  }
  const bool is_demo = options.source == EpisodeSource::kDemo;
  std::map<std::string, std::string> renamed;
  for (const auto& name : sorted_demo_names(data)) {
    const std::string origin = origin_key(file_name, name);
    if (auto it = state.origins.find(origin); it != state.origins.end()) {
      throw Error("already in the store as " + it->second + " (the same file imported twice?)", {path, name, ""});
    }
    H5::Group demo_group = data.openGroup(name);
    RawDemo raw = read_raw_demo(demo_group, path, name);
    Episode episode;
    episode.info.name = name;
    episode.info.num_samples = raw.num_samples;
    episode.info.task_id = state.task_ids[task_name];
    episode.info.task_name = task_name;
    episode.info.instruction = instruction;
    // Outcomes: demonstrations succeed unless told otherwise; a rollout must say.
    std::optional<bool> told = outcome_from_file(state, options, file_name, name);
    // A demo file's rewards are a recording convention (LIBERO writes 1 at the end of every
    // demo), not an outcome: only a rollout's are read.
    std::optional<RecordedOutcome> recorded = recorded_outcome(demo_group, raw.num_samples, !is_demo);
    if (told && recorded && *told != recorded->success) {
      throw Error(std::string("the outcomes file says ") + (*told ? "success" : "failure") + " but the file's " +
                      (recorded->from_rewards ? "rewards say " : "success attribute says ") +
                      (recorded->success ? "success" : "failure"),
                  {path, name, ""});
    }
    if (told) {
      episode.info.success = *told;
      result.outcomes_from_file += 1;
    } else if (recorded) {
      episode.info.success = recorded->success;
      (recorded->from_rewards ? result.outcomes_from_rewards : result.outcomes_from_attr) += 1;
    } else if (is_demo) {
      episode.info.success = true;
    } else {
      throw Error(source_name(options.source) +
                      " without an outcome: the file records none (no success attribute, no sparse 0/1 rewards) and "
                      "no --outcomes file names it (CSV episode,success)",
                  {path, name, ""});
    }
    episode.info.source = options.source;
    episode.info.round = options.round;
    episode.info.step_limit = options.step_limit;
    episode.info.origin_file = file_name;
    episode.info.origin_demo = name;
    episode.actions = std::move(raw.actions);
    if (options.format == ImportFormat::kLibero) {
      const auto& ee = require(raw, "ee_states", path, name);
      const auto& gripper = require(raw, "gripper_states", path, name);
      const auto& joints = require(raw, "joint_states", path, name);
      for (const auto* part : {&ee, &gripper, &joints}) {
        if (part->rows() != raw.num_samples) {
          throw Error("has " + std::to_string(part->rows()) + " frames, expected " + std::to_string(raw.num_samples),
                      {path, name, "obs"});
        }
      }
      episode.float_obs[kObsProprio] = concat_features({&ee, &gripper});
      episode.float_obs[kObsState] = concat_features({&ee, &gripper, &joints});
    } else {
      std::vector<const NdArray<float>*> state_parts;
      for (const auto& [key, array] : raw.floats) state_parts.push_back(&array);
      if (state_parts.empty()) throw Error("no low-dimensional observations", {path, name, "obs"});
      for (const auto* part : state_parts) {
        if (part->rows() != raw.num_samples) {
          throw Error("observations have different lengths", {path, name, "obs"});
        }
      }
      episode.float_obs[kObsState] = concat_features(state_parts);
      std::vector<const NdArray<float>*> proprio_parts;
      for (const char* key : {"robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos"}) {
        auto it = raw.floats.find(key);
        if (it != raw.floats.end()) proprio_parts.push_back(&it->second);
      }
      if (!proprio_parts.empty()) episode.float_obs[kObsProprio] = concat_features(proprio_parts);
    }
    for (auto& [key, array] : raw.floats) episode.float_obs.emplace(key, std::move(array));
    for (auto& [key, array] : raw.images) {
      std::string our_key = key;
      if (key == "agentview_image") our_key = kObsAgentviewRgb;
      if (key == "robot0_eye_in_hand_image") our_key = kObsEyeInHandRgb;
      episode.image_obs[our_key] = std::move(array);
    }
    episode.phase.assign(static_cast<size_t>(raw.num_samples), -1);
    episode.progress.assign(static_cast<size_t>(raw.num_samples), std::numeric_limits<float>::quiet_NaN());
    try {
      check_episode(episode, path);
    } catch (const Error& e) {
      throw Error(e.message(), {path, name, e.context().key});
    }
    renamed[name] = writer.add(episode);
    state.origins[origin] = renamed[name];
    result.episodes += 1;
    result.frames += raw.num_samples;
    result.successes += episode.info.success ? 1 : 0;
  }
  if (options.format == ImportFormat::kRobomimic && hdf5::has_child(file, "mask")) {
    H5::Group mask = file.openGroup("mask");
    for (const auto& key : hdf5::child_names(mask)) {
      for (const auto& member : hdf5::read_string_list(mask, key)) {
        auto it = renamed.find(member);
        if (it != renamed.end()) state.masks[key].push_back(it->second);
      }
    }
  }
}

// What an appended store brings: its tasks, env_args, masks and origins.
void start_from_store(const std::string& out_path, ImportState& state) {
  EpisodeReader existing(out_path);
  for (const auto& info : existing.episodes()) {
    if (!info.task_name.empty() && !state.task_ids.count(info.task_name)) state.task_ids[info.task_name] = info.task_id;
    if (!info.origin_file.empty()) state.origins[origin_key(info.origin_file, info.origin_demo)] = info.name;
  }
  state.masks = existing.dataset_info().masks;
  try {
    auto j = nlohmann::json::parse(existing.dataset_info().env_args);
    if (j.is_object()) {
      state.env_args_all = j;
    } else {
      state.env_args_kept = true;
    }
  } catch (const std::exception&) {
    state.env_args_kept = true;
  }
}

}  // namespace

std::map<std::string, EpisodeOutcome> read_episode_outcomes(const std::string& path) {
  const std::string text = read_text_file(path);
  std::map<std::string, EpisodeOutcome> out;
  const std::string ext = lower(std::filesystem::path(path).extension().string());
  if (ext == ".json") {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(text);
    } catch (const std::exception& e) {
      throw Error(std::string("invalid JSON: ") + e.what(), {path, "", ""});
    }
    auto success_of = [&](const nlohmann::json& v, const std::string& episode, const std::string& row) {
      if (v.is_boolean()) return v.get<bool>();
      if (v.is_number_integer()) return parse_success_cell(std::to_string(v.get<int64_t>()), {path, episode, row});
      if (v.is_string()) return parse_success_cell(v.get<std::string>(), {path, episode, row});
      throw Error("success must be true/false, 1/0 or \"success\"/\"failure\"", {path, episode, row});
    };
    if (j.is_object()) {
      for (const auto& [episode, value] : j.items()) add_outcome(out, episode, success_of(value, episode, episode), episode, path);
    } else if (j.is_array()) {
      for (size_t i = 0; i < j.size(); ++i) {
        const std::string row = "[" + std::to_string(i) + "]";
        const auto& item = j[i];
        if (!item.is_object() || !item.contains("episode") || !item["episode"].is_string() || !item.contains("success")) {
          throw Error("expected {\"episode\": NAME, \"success\": true|false}", {path, "", row});
        }
        const std::string episode = item["episode"].get<std::string>();
        add_outcome(out, episode, success_of(item["success"], episode, row), row, path);
      }
    } else {
      throw Error("expected an object {NAME: true|false} or an array of {\"episode\", \"success\"}", {path, "", ""});
    }
    return out;
  }
  if (ext != ".csv") throw Error("an outcomes file is .csv or .json", {path, "", ""});
  bool header = false;
  for (const CsvRow& line : csv_rows(text)) {
    const std::string& row = line.row;
    const std::vector<std::string>& cells = line.cells;
    if (!header) {
      if (cells != std::vector<std::string>{"episode", "success"}) {
        throw Error("the header must be episode,success", {path, "", row});
      }
      header = true;
      continue;
    }
    if (cells.size() != 2) throw Error("has " + std::to_string(cells.size()) + " cells, the header 2", {path, "", row});
    add_outcome(out, cells[0], parse_success_cell(cells[1], {path, cells[0], row}), row, path);
  }
  if (!header) throw Error("no header line (expected episode,success)", {path, "", ""});
  return out;
}

std::map<std::string, int64_t> source_frame_counts(const std::string& path) {
  if (!std::filesystem::exists(path)) throw Error("no such file", {path, "", ""});
  hdf5::ReadingFile reading(path);
  std::map<std::string, int64_t> counts;
  try {
    H5::H5File file = hdf5::open_read(path);
    if (!hdf5::has_child(file, "data")) throw Error("missing group", {path, "", "data"});
    H5::Group data = file.openGroup("data");
    for (const auto& name : sorted_demo_names(data)) {
      H5::Group demo = data.openGroup(name);
      if (auto n = hdf5::read_int_attr(demo, "num_samples")) {
        counts[name] = *n;
      } else if (hdf5::has_child(demo, "actions")) {
        auto shape = hdf5::dataset_shape(demo.openDataSet("actions"));
        counts[name] = shape.empty() ? 0 : shape[0];
      } else {
        throw Error("missing dataset", {path, name, "actions"});
      }
    }
  } catch (const H5::Exception& e) {
    throw Error("cannot read: " + e.getDetailMsg(), {path, "", ""});
  }
  return counts;
}

ImportResult import_files(const std::vector<std::string>& inputs, const std::string& out_path,
                          const ImportOptions& options) {
  if (inputs.empty()) throw Error("no input files to import");
  for (const auto& input : inputs) {
    if (std::filesystem::exists(out_path) && std::filesystem::equivalent(input, out_path)) {
      throw Error("output would overwrite an input", {out_path, "", "--out"});
    }
  }
  if (options.append && !std::filesystem::exists(out_path)) {
    throw Error("no store to append to (drop --append to write a new one)", {out_path, "", "--out"});
  }
  ImportResult result;
  ImportState state;
  if (!options.outcomes_path.empty()) state.outcomes = read_episode_outcomes(options.outcomes_path);
  if (options.append) start_from_store(out_path, state);
  const char* format_name = options.format == ImportFormat::kLibero ? "LIBERO" : "robomimic";
  // Which input files hold each demo name: a bare name in the outcomes file must be unique.
  for (const auto& path : inputs) {
    try {
      hdf5::ReadingFile reading(path);
      H5::H5File file = hdf5::open_read(path);
      if (!hdf5::has_child(file, "data")) throw Error("missing group", {path, "", "data"});
      const std::string file_name = std::filesystem::path(path).filename().string();
      for (const auto& name : sorted_demo_names(file.openGroup("data"))) state.files_of_demo[name].push_back(file_name);
    } catch (const H5::Exception& e) {
      throw Error("cannot read as a " + std::string(format_name) + " file: " + e.getDetailMsg(), {path, "", ""});
    }
  }
  EpisodeWriter writer = options.append ? EpisodeWriter::append(out_path) : EpisodeWriter::create(out_path);
  for (const auto& path : inputs) {
    try {
      import_one_file(path, options, writer, state, result);
    } catch (const H5::Exception& e) {
      throw Error("cannot read as a " + std::string(format_name) + " file: " + e.getDetailMsg(), {path, "", ""});
    }
  }
  for (const auto& [episode, outcome] : state.outcomes) {
    if (!state.outcomes_used.count(episode)) {
      throw Error("names no episode of the input files (demo names as in the input file, or FILE:DEMO)",
                  {options.outcomes_path, episode, outcome.row});
    }
  }
  for (const auto& [key, members] : state.masks) writer.set_mask(key, members);
  if (!state.env_args_kept) writer.set_env_args(state.env_args_all.dump());
  writer.commit();
  result.tasks = static_cast<int64_t>(state.tasks_now.size());
  return result;
}

}  // namespace pace

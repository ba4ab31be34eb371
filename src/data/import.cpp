#include "data/import.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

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

// One input file's demos into the writer (task ids, env_args and masks gathered across files).
void import_one_file(const std::string& path, const ImportOptions& options, EpisodeWriter& writer,
                     std::map<std::string, int64_t>& task_ids, nlohmann::json& env_args_all,
                     std::map<std::string, std::vector<std::string>>& masks, ImportResult& result) {
  hdf5::ReadingFile reading(path);
  H5::H5File file = hdf5::open_read(path);
  if (!hdf5::has_child(file, "data")) throw Error("missing group", {path, "", "data"});
  H5::Group data = file.openGroup("data");
  std::string env_args = hdf5::read_string_attr(data, "env_args").value_or("{}");
  std::string task_name;
  std::string instruction;
  if (options.format == ImportFormat::kLibero) {
    auto problem_info = hdf5::read_string_attr(data, "problem_info");
    if (!problem_info) throw Error("missing attribute (not a LIBERO file?)", {path, "data", "problem_info"});
    try {
      instruction = nlohmann::json::parse(*problem_info).at("language_instruction").get<std::string>();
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
  if (!task_ids.count(task_name)) task_ids[task_name] = static_cast<int64_t>(task_ids.size());
  try {
    env_args_all[task_name] = nlohmann::json::parse(env_args);
  } catch (const std::exception&) {
    env_args_all[task_name] = env_args;
  }
  std::map<std::string, std::string> renamed;
  for (const auto& name : sorted_demo_names(data)) {
    H5::Group demo_group = data.openGroup(name);
    RawDemo raw = read_raw_demo(demo_group, path, name);
    Episode episode;
    episode.info.name = name;
    episode.info.num_samples = raw.num_samples;
    episode.info.task_id = task_ids[task_name];
    episode.info.task_name = task_name;
    episode.info.instruction = instruction;
    episode.info.success = true;  // demonstrations from demonstrators
    episode.info.source = EpisodeSource::kDemo;
    episode.info.step_limit = options.step_limit;
    episode.info.origin_file = std::filesystem::path(path).filename().string();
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
    result.episodes += 1;
    result.frames += raw.num_samples;
  }
  if (options.format == ImportFormat::kRobomimic && hdf5::has_child(file, "mask")) {
    H5::Group mask = file.openGroup("mask");
    for (const auto& key : hdf5::child_names(mask)) {
      for (const auto& member : hdf5::read_string_list(mask, key)) {
        auto it = renamed.find(member);
        if (it != renamed.end()) masks[key].push_back(it->second);
      }
    }
  }
}

}  // namespace

ImportResult import_files(const std::vector<std::string>& inputs, const std::string& out_path,
                          const ImportOptions& options) {
  if (inputs.empty()) throw Error("no input files to import");
  for (const auto& input : inputs) {
    if (std::filesystem::exists(out_path) && std::filesystem::equivalent(input, out_path)) {
      throw Error("output would overwrite an input", {out_path, "", "--out"});
    }
  }
  ImportResult result;
  std::map<std::string, int64_t> task_ids;  // task name -> id, in order of first appearance
  nlohmann::json env_args_all = nlohmann::json::object();
  EpisodeWriter writer = EpisodeWriter::create(out_path);
  std::map<std::string, std::vector<std::string>> masks;

  for (const auto& path : inputs) {
    try {
      import_one_file(path, options, writer, task_ids, env_args_all, masks, result);
    } catch (const H5::Exception& e) {
      throw Error("cannot read as a " + std::string(options.format == ImportFormat::kLibero ? "LIBERO" : "robomimic") +
                      " file: " + e.getDetailMsg(),
                  {path, "", ""});
    }
  }
  for (const auto& [key, members] : masks) writer.set_mask(key, members);
  writer.set_env_args(env_args_all.dump());
  writer.commit();
  result.tasks = static_cast<int64_t>(task_ids.size());
  return result;
}

}  // namespace pace

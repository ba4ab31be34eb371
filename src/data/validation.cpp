#include "data/validation.h"

#include <cmath>
#include <set>

#include "core/error.h"
#include "data/episode_store.h"
#include "data/hdf5_guard.h"
#include "data/hdf5_io.h"

namespace pace {

namespace {

template <class T>
void check_rows(const NdArray<T>& array, int64_t T_frames, const ErrorContext& where) {
  if (array.shape.empty() || array.rows() != T_frames) {
    throw Error("has " + std::to_string(array.rows()) + " frames, expected num_samples = " + std::to_string(T_frames) +
                    " (shape " + shape_to_string(array.shape) + ")",
                where);
  }
}

void check_finite(const NdArray<float>& array, const ErrorContext& where) {
  const int64_t row = array.row_size();
  for (size_t i = 0; i < array.values.size(); ++i) {
    if (!std::isfinite(array.values[i])) {
      int64_t t = row > 0 ? static_cast<int64_t>(i) / row : 0;
      throw Error(std::string(std::isnan(array.values[i]) ? "NaN" : "Inf") + " at frame " + std::to_string(t), where);
    }
  }
}

}  // namespace

void check_episode(const Episode& episode, const std::string& file) {
  const std::string& name = episode.info.name;
  const int64_t T = episode.info.num_samples;
  if (T <= 0) throw Error("zero-length episode", {file, name, "num_samples"});
  check_rows(episode.actions, T, {file, name, "actions"});
  if (episode.actions.shape.size() != 2 || episode.actions.shape[1] != kActionDim) {
    throw Error("expected shape [T," + std::to_string(kActionDim) + "], got " + shape_to_string(episode.actions.shape),
                {file, name, "actions"});
  }
  check_finite(episode.actions, {file, name, "actions"});
  for (const auto& [key, array] : episode.float_obs) {
    ErrorContext where{file, name, "obs/" + key};
    check_rows(array, T, where);
    check_finite(array, where);
  }
  for (const auto& [key, array] : episode.image_obs) {
    ErrorContext where{file, name, "obs/" + key};
    check_rows(array, T, where);
    if (array.shape.size() != 4 || array.shape[3] != 3) {
      throw Error("expected uint8 images [T,H,W,3], got " + shape_to_string(array.shape), where);
    }
  }
  if (static_cast<int64_t>(episode.phase.size()) != T) {
    throw Error("has " + std::to_string(episode.phase.size()) + " frames, expected " + std::to_string(T),
                {file, name, "phase"});
  }
  for (size_t t = 0; t < episode.phase.size(); ++t) {
    int16_t p = episode.phase[t];
    if (p < -1 || (episode.info.num_phases > 0 && p >= episode.info.num_phases)) {
      throw Error("phase " + std::to_string(p) + " out of range at frame " + std::to_string(t), {file, name, "phase"});
    }
  }
  auto check_progress = [&](const std::vector<float>& progress, const std::string& key) {
    if (static_cast<int64_t>(progress.size()) != T) {
      throw Error("has " + std::to_string(progress.size()) + " frames, expected " + std::to_string(T),
                  {file, name, key});
    }
    for (size_t t = 0; t < progress.size(); ++t) {
      float v = progress[t];
      if (std::isnan(v)) continue;  // unknown
      if (!(v >= 0.0f && v <= 1.0f)) {
        throw Error("value " + std::to_string(v) + " outside [0,1] at frame " + std::to_string(t), {file, name, key});
      }
    }
  };
  check_progress(episode.progress, "progress");
  if (!episode.progress_external.empty()) check_progress(episode.progress_external, "progress_external");
}

ValidationReport validate_store(const std::string& path) {
  ValidationReport report;
  std::unique_ptr<EpisodeReader> reader;
  try {
    reader = std::make_unique<EpisodeReader>(path);
  } catch (const Error& e) {
    report.problems.push_back(e.what());
    return report;
  }
  std::set<std::string> names;
  std::map<int64_t, std::string> task_names;
  std::map<int64_t, std::pair<int64_t, std::string>> task_phases;  // task_id -> (num_phases, first demo)
  int64_t frames = 0;
  for (const auto& info : reader->episodes()) {
    names.insert(info.name);
    try {
      Episode episode = reader->read(info.name);
      frames += episode.length();
      report.frames_checked += episode.length();
      if (!task_names.count(info.task_id)) {
        task_names[info.task_id] = info.task_name;
      } else if (task_names[info.task_id] != info.task_name) {
        throw Error("task_id " + std::to_string(info.task_id) + " is named '" + info.task_name + "' here but '" +
                        task_names[info.task_id] + "' elsewhere",
                    {path, info.name, "task_name"});
      }
      // A task has one phase count (the critic sizes its phase head per task from it).
      auto phases = task_phases.emplace(info.task_id, std::make_pair(info.num_phases, info.name)).first->second;
      if (phases.first != info.num_phases) {
        throw Error("num_phases = " + std::to_string(info.num_phases) + " but " + phases.second +
                        " of the same task has " + std::to_string(phases.first),
                    {path, info.name, "num_phases"});
      }
    } catch (const Error& e) {
      report.problems.push_back(e.what());
    }
    report.episodes_checked += 1;
  }
  if (reader->episodes().empty())
    report.problems.push_back(Error("store holds no episodes", {path, "", "data"}).what());
  // data/total must equal the frames stored (robomimic relies on it).
  try {
    hdf5::ReadingFile reading(path);
    H5::H5File file = hdf5::open_read(path);
    H5::Group data = file.openGroup("data");
    auto total = hdf5::read_int_attr(data, "total");
    if (!total) {
      report.problems.push_back(Error("missing attribute", {path, "data", "total"}).what());
    } else if (*total != frames && report.problems.empty()) {
      report.problems.push_back(
          Error("total = " + std::to_string(*total) + " but the demos hold " + std::to_string(frames) + " frames",
                {path, "data", "total"})
              .what());
    }
  } catch (const Error& e) {
    report.problems.push_back(e.what());
  } catch (const H5::Exception& e) {
    report.problems.push_back(Error(e.getDetailMsg(), {path, "data", ""}).what());
  }
  for (const auto& [mask_name, members] : reader->dataset_info().masks) {
    std::set<std::string> seen;
    for (const auto& member : members) {
      if (!names.count(member)) {
        report.problems.push_back(
            Error("lists '" + member + "', which is not in data/", {path, "", "mask/" + mask_name}).what());
      }
      if (!seen.insert(member).second) {
        report.problems.push_back(Error("lists '" + member + "' twice", {path, "", "mask/" + mask_name}).what());
      }
    }
  }
  const auto& masks = reader->dataset_info().masks;
  if (masks.count("train") && masks.count("valid")) {
    std::set<std::string> train(masks.at("train").begin(), masks.at("train").end());
    for (const auto& v : masks.at("valid")) {
      if (train.count(v)) {
        report.problems.push_back(
            Error("'" + v + "' is in both mask/train and mask/valid", {path, "", "mask/valid"}).what());
      }
    }
  }
  return report;
}

}  // namespace pace

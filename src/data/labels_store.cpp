#include "data/labels_store.h"

#include <set>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/episode_store.h"
#include "data/hdf5_guard.h"
#include "data/hdf5_io.h"
#include "data/hdf5_write_driver.h"

namespace pace {

int64_t EpisodeLabels::length() const {
  if (!floats.empty()) return static_cast<int64_t>(floats.begin()->second.size());
  if (!ints.empty()) return static_cast<int64_t>(ints.begin()->second.size());
  return 0;
}

namespace {

// Where one episode's columns go: the group path below the root, and attributes for it.
struct LabelsPlace {
  std::vector<std::string> groups;  // e.g. {"data", "demo_3"} or {"KITCHEN.hdf5", "demo_0"}
  std::string pace_demo;            // written as an attribute when not empty
};

void write_labels_at(const std::string& path, const LabelsFile& labels, const std::string& attrs_group,
                     const std::map<std::string, LabelsPlace>& places) {
  AtomicFile target(path);
  // Outlives the file: the driver reports a failed write (a full disk) into it.
  hdf5::WriteFailure failure;
  try {
    H5::H5File file = hdf5::create_truncate(target.temp_path(), &failure);
    H5::Group data = attrs_group.empty() ? file.openGroup("/") : file.createGroup(attrs_group);
    for (const auto& [key, value] : labels.number_attrs) hdf5::write_double_attr(data, key, value);
    for (const auto& [key, value] : labels.string_attrs) hdf5::write_string_attr(data, key, value);
    std::set<std::string> created;  // group paths made so far
    if (!attrs_group.empty()) created.insert("/" + attrs_group);
    for (const auto& [name, episode] : labels.episodes) {
      const LabelsPlace& place = places.at(name);
      const int64_t T = episode.length();
      for (const auto& [key, column] : episode.floats) {
        if (static_cast<int64_t>(column.size()) != T) throw Error("label columns differ in length", {path, name, key});
      }
      for (const auto& [key, column] : episode.ints) {
        if (static_cast<int64_t>(column.size()) != T) throw Error("label columns differ in length", {path, name, key});
      }
      std::string group_path;
      for (const auto& g : place.groups) {
        group_path += "/" + g;
        if (created.insert(group_path).second) file.createGroup(group_path);
      }
      H5::Group demo = file.openGroup(group_path);
      hdf5::write_int_attr(demo, "num_samples", T);
      if (!place.pace_demo.empty()) hdf5::write_string_attr(demo, "pace_demo", place.pace_demo);
      for (const auto& [key, column] : episode.floats) hdf5::write_float_vector(demo, key, column);
      for (const auto& [key, column] : episode.ints) hdf5::write_i16_vector(demo, key, column);
      // Once an episode, as the store writer: after a failed write the driver holds what
      // follows in memory (hdf5_write_driver.h).
      hdf5::throw_if_failed(failure, path, "the labels file");
    }
    // Closing flushes the metadata: a full disk shows here, before the rename.
    data.close();
    file.close();
  } catch (const H5::Exception& e) {
    hdf5::throw_if_failed(failure, path, "the labels file");
    throw Error("cannot write labels: " + e.getDetailMsg(), {path, "", ""});
  } catch (const Error&) {
    hdf5::throw_if_failed(failure, path, "the labels file");
    throw;
  }
  hdf5::throw_if_failed(failure, path, "the labels file");
  target.commit();
}

}  // namespace

void write_labels(const std::string& path, const LabelsFile& labels) {
  std::map<std::string, LabelsPlace> places;
  for (const auto& [name, episode] : labels.episodes) places[name] = LabelsPlace{{"data", name}, ""};
  write_labels_at(path, labels, "data", places);
}

void write_labels_by_origin(const std::string& path, const LabelsFile& labels, const EpisodeReader& data) {
  std::map<std::string, LabelsPlace> places;
  for (const auto& info : data.episodes()) {
    if (!labels.episodes.count(info.name)) continue;
    if (info.origin_file.empty()) {
      throw Error("has no origin (not imported by `pace data import`): nothing to key its labels by", {data.path(), info.name, ""});
    }
    places[info.name] = LabelsPlace{{info.origin_file, info.origin_demo}, info.name};
  }
  for (const auto& [name, episode] : labels.episodes) {
    if (!places.count(name)) throw Error("labels a demo that " + data.path() + " does not have", {path, name, ""});
  }
  write_labels_at(path, labels, "", places);
}

LabelsFile read_labels(const std::string& path) {
  hdf5::ReadingFile reading(path);
  H5::H5File file = hdf5::open_read(path);
  if (!hdf5::has_child(file, "data")) throw Error("missing group", {path, "", "data"});
  LabelsFile labels;
  try {
    H5::Group data = file.openGroup("data");
    for (int i = 0; i < data.getNumAttrs(); ++i) {
      H5::Attribute attr = data.openAttribute(static_cast<unsigned>(i));
      std::string key = attr.getName();
      if (attr.getTypeClass() == H5T_STRING) {
        labels.string_attrs[key] = hdf5::read_string_attr(data, key).value_or("");
      } else {
        labels.number_attrs[key] = hdf5::read_double_attr(data, key).value_or(0.0);
      }
    }
    for (const auto& name : hdf5::child_names(data)) {
      if (data.childObjType(name) != H5O_TYPE_GROUP) continue;
      H5::Group demo = data.openGroup(name);
      EpisodeLabels episode;
      for (const auto& key : hdf5::child_names(demo)) {
        H5::DataSet dataset = demo.openDataSet(key);
        if (dataset.getTypeClass() == H5T_FLOAT) {
          episode.floats[key] = hdf5::read_float_vector(demo, key);
        } else {
          episode.ints[key] = hdf5::read_i16_vector(demo, key);
        }
      }
      labels.episodes[name] = std::move(episode);
    }
  } catch (const H5::Exception& e) {
    throw Error("cannot read labels: " + e.getDetailMsg(), {path, "", ""});
  }
  return labels;
}

void check_labels_match(const LabelsFile& labels, const std::string& labels_path, const EpisodeReader& data) {
  for (const auto& info : data.episodes()) {
    auto it = labels.episodes.find(info.name);
    if (it == labels.episodes.end()) {
      throw Error("no labels for demo of " + data.path(), {labels_path, info.name, ""});
    }
    for (const auto& [key, column] : it->second.floats) {
      if (static_cast<int64_t>(column.size()) != info.num_samples) {
        throw Error("has " + std::to_string(column.size()) + " frames but the demo in " + data.path() + " has " +
                        std::to_string(info.num_samples),
                    {labels_path, info.name, key});
      }
    }
    for (const auto& [key, column] : it->second.ints) {
      if (static_cast<int64_t>(column.size()) != info.num_samples) {
        throw Error("has " + std::to_string(column.size()) + " frames but the demo in " + data.path() + " has " +
                        std::to_string(info.num_samples),
                    {labels_path, info.name, key});
      }
    }
  }
  if (labels.episodes.size() != data.episodes().size()) {
    for (const auto& [name, episode] : labels.episodes) {
      bool found = false;
      for (const auto& info : data.episodes()) found = found || info.name == name;
      if (!found) throw Error("labels a demo that " + data.path() + " does not have", {labels_path, name, ""});
    }
  }
}

}  // namespace pace

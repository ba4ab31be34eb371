#include "data/episode_store.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/hdf5_guard.h"
#include "data/hdf5_io.h"
#include "data/hdf5_write_driver.h"

namespace pace {

namespace {

constexpr int64_t kImageChunkFrames = 8;
constexpr int kImageDeflateLevel = 4;
constexpr int64_t kFormatVersion = 1;

// demo_12 -> 12; anything else -> -1.
int64_t demo_index(const std::string& name) {
  const std::string prefix = "demo_";
  if (name.rfind(prefix, 0) != 0 || name.size() == prefix.size()) return -1;
  int64_t value = 0;
  for (size_t i = prefix.size(); i < name.size(); ++i) {
    if (name[i] < '0' || name[i] > '9') return -1;
    value = value * 10 + (name[i] - '0');
  }
  return value;
}

void sort_demo_names(std::vector<std::string>& names) {
  std::stable_sort(names.begin(), names.end(), [](const std::string& a, const std::string& b) {
    int64_t ia = demo_index(a), ib = demo_index(b);
    if (ia >= 0 && ib >= 0) return ia < ib;
    if ((ia >= 0) != (ib >= 0)) return ia >= 0;
    return a < b;
  });
}

bool is_image_dataset(const H5::DataSet& dataset) {
  return dataset.getTypeClass() == H5T_INTEGER && dataset.getDataType().getSize() == 1 &&
         hdf5::dataset_shape(dataset).size() == 4;
}

EpisodeInfo read_info(const H5::Group& demo, const std::string& name, const std::string& file) {
  EpisodeInfo info;
  info.name = name;
  auto num_samples = hdf5::read_int_attr(demo, "num_samples");
  if (num_samples) {
    info.num_samples = *num_samples;
  } else if (hdf5::has_child(demo, "actions")) {
    // Some robomimic exports omit num_samples; the actions' length is the truth then.
    info.num_samples = hdf5::dataset_shape(demo.openDataSet("actions")).at(0);
  } else {
    throw Error("missing attribute and no actions to infer it from", {file, name, "num_samples"});
  }
  info.task_id = hdf5::read_int_attr(demo, "task_id").value_or(-1);
  info.task_name = hdf5::read_string_attr(demo, "task_name").value_or("");
  info.instruction = hdf5::read_string_attr(demo, "instruction").value_or("");
  info.success = hdf5::read_int_attr(demo, "success").value_or(0) != 0;
  if (auto source = hdf5::read_string_attr(demo, "source")) {
    try {
      info.source = parse_source(*source);
    } catch (const Error& e) {
      throw Error(e.message(), {file, name, "source"});
    }
  }
  info.round = hdf5::read_int_attr(demo, "round").value_or(0);
  info.seed = hdf5::read_int_attr(demo, "seed").value_or(0);
  // LIBERO stores the simulator state vector under init_state; only a scalar is our index.
  if (demo.attrExists("init_state") && demo.openAttribute("init_state").getSpace().getSimpleExtentNpoints() == 1) {
    info.init_state = hdf5::read_int_attr(demo, "init_state").value_or(-1);
  }
  info.step_limit = hdf5::read_int_attr(demo, "step_limit").value_or(0);
  info.num_phases = hdf5::read_int_attr(demo, "num_phases").value_or(0);
  info.origin_file = hdf5::read_string_attr(demo, "origin_file").value_or("");
  info.origin_demo = hdf5::read_string_attr(demo, "origin_demo").value_or("");
  return info;
}

}  // namespace

// ---------------------------------------------------------------- reader

struct EpisodeReader::Impl {
  std::string path;
  H5::H5File file;
  H5::Group data;
  std::vector<EpisodeInfo> episodes;
  DatasetInfo info;
};

EpisodeReader::EpisodeReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  hdf5::ReadingFile reading(path);
  impl_->path = path;
  impl_->file = hdf5::open_read(path);
  if (!hdf5::has_child(impl_->file, "data")) throw Error("missing group", {path, "", "data"});
  try {
    impl_->data = impl_->file.openGroup("data");
    impl_->info.env_args = hdf5::read_string_attr(impl_->data, "env_args").value_or("{}");
    std::vector<std::string> names;
    for (const auto& child : hdf5::child_names(impl_->data)) {
      if (impl_->data.childObjType(child) == H5O_TYPE_GROUP) names.push_back(child);
    }
    sort_demo_names(names);
    for (const auto& name : names) {
      H5::Group demo = impl_->data.openGroup(name);
      impl_->episodes.push_back(read_info(demo, name, path));
    }
    if (hdf5::has_child(impl_->file, "mask")) {
      H5::Group mask = impl_->file.openGroup("mask");
      for (const auto& key : hdf5::child_names(mask)) {
        impl_->info.masks[key] = hdf5::read_string_list(mask, key);
      }
    }
  } catch (const H5::Exception& e) {
    throw Error("cannot read store index: " + e.getDetailMsg(), {path, "", ""});
  }
}

EpisodeReader::~EpisodeReader() = default;
EpisodeReader::EpisodeReader(EpisodeReader&&) noexcept = default;
EpisodeReader& EpisodeReader::operator=(EpisodeReader&&) noexcept = default;

const std::string& EpisodeReader::path() const { return impl_->path; }
const std::vector<EpisodeInfo>& EpisodeReader::episodes() const { return impl_->episodes; }
const DatasetInfo& EpisodeReader::dataset_info() const { return impl_->info; }

std::vector<ObsKeyInfo> EpisodeReader::obs_keys(const std::string& episode_name) const {
  hdf5::ReadingFile reading(impl_->path);
  std::vector<ObsKeyInfo> keys;
  if (!hdf5::has_child(impl_->data, episode_name)) {
    throw Error("no such episode", {impl_->path, episode_name, ""});
  }
  H5::Group demo = impl_->data.openGroup(episode_name);
  if (!hdf5::has_child(demo, "obs")) return keys;
  H5::Group obs = demo.openGroup("obs");
  for (const auto& key : hdf5::child_names(obs)) {
    if (obs.childObjType(key) != H5O_TYPE_DATASET) continue;
    H5::DataSet dataset = obs.openDataSet(key);
    ObsKeyInfo info;
    info.key = key;
    auto shape = hdf5::dataset_shape(dataset);
    info.shape.assign(shape.begin() + (shape.empty() ? 0 : 1), shape.end());
    info.is_image = is_image_dataset(dataset);
    keys.push_back(info);
  }
  return keys;
}

Episode EpisodeReader::read(const std::string& episode_name, const ReadOptions& options) const {
  auto it = std::find_if(impl_->episodes.begin(), impl_->episodes.end(),
                         [&](const EpisodeInfo& e) { return e.name == episode_name; });
  if (it == impl_->episodes.end()) throw Error("no such episode", {impl_->path, episode_name, ""});
  hdf5::ReadingFile reading(impl_->path);
  Episode episode;
  episode.info = *it;
  const int64_t T = episode.info.num_samples;
  try {
    H5::Group demo = impl_->data.openGroup(episode_name);
    episode.actions = hdf5::read_float_array(demo, "actions");
    if (hdf5::has_child(demo, "obs")) {
      H5::Group obs = demo.openGroup("obs");
      for (const auto& key : hdf5::child_names(obs)) {
        if (obs.childObjType(key) != H5O_TYPE_DATASET) continue;
        if (!options.only_obs_keys.empty() && !options.only_obs_keys.count(key)) continue;
        H5::DataSet dataset = obs.openDataSet(key);
        if (is_image_dataset(dataset)) {
          if (options.images) episode.image_obs[key] = hdf5::read_u8_array(obs, key);
        } else {
          episode.float_obs[key] = hdf5::read_float_array(obs, key);
        }
      }
    }
    episode.phase = hdf5::has_child(demo, "phase") ? hdf5::read_i16_vector(demo, "phase")
                                                   : std::vector<int16_t>(static_cast<size_t>(T), -1);
    episode.progress = hdf5::has_child(demo, "progress")
                           ? hdf5::read_float_vector(demo, "progress")
                           : std::vector<float>(static_cast<size_t>(T), std::numeric_limits<float>::quiet_NaN());
    if (hdf5::has_child(demo, "progress_external")) {
      episode.progress_external = hdf5::read_float_vector(demo, "progress_external");
    }
  } catch (const H5::Exception& e) {
    throw Error("cannot read episode: " + e.getDetailMsg(), {impl_->path, episode_name, ""});
  }
  check_episode(episode, impl_->path);
  return episode;
}

// ---------------------------------------------------------------- writer

struct EpisodeWriter::Impl {
  std::unique_ptr<AtomicFile> target;
  // Declared before `file`, so that it outlives it: the driver reports into it until the
  // file is closed (hdf5_write_driver.h).
  hdf5::WriteFailure failure;
  H5::H5File file;
  H5::Group data;
  int64_t next_index = 0;
  bool committed = false;

  // A write that failed (a full disk) is the cause of whatever failed after it: named so.
  void check_written() const { hdf5::throw_if_failed(failure, target->final_path(), "the store"); }
  void check_open() const {
    if (!target || committed) throw Error("episode writer is closed");
    check_written();
  }
};

EpisodeWriter::EpisodeWriter() : impl_(std::make_unique<Impl>()) {}

EpisodeWriter::~EpisodeWriter() = default;
EpisodeWriter::EpisodeWriter(EpisodeWriter&&) noexcept = default;
EpisodeWriter& EpisodeWriter::operator=(EpisodeWriter&&) noexcept = default;

EpisodeWriter EpisodeWriter::create(const std::string& path, const std::string& env_args) {
  EpisodeWriter writer;
  writer.impl_->target = std::make_unique<AtomicFile>(path);
  writer.impl_->file = hdf5::create_truncate(writer.impl_->target->temp_path(), &writer.impl_->failure);
  try {
    writer.impl_->data = writer.impl_->file.createGroup("data");
    hdf5::write_string_attr(writer.impl_->data, "env_args", env_args);
    hdf5::write_int_attr(writer.impl_->data, "pace_format", kFormatVersion);
    hdf5::write_int_attr(writer.impl_->data, "total", 0);
  } catch (const H5::Exception& e) {
    writer.impl_->check_written();
    throw Error("cannot write store: " + e.getDetailMsg(), {path, "", "data"});
  } catch (const Error&) {
    writer.impl_->check_written();
    throw;
  }
  writer.impl_->check_written();
  return writer;
}

EpisodeWriter EpisodeWriter::append(const std::string& path) {
  // Validate the existing file before copying it: an append never "repairs" a bad store.
  { EpisodeReader existing(path); }
  EpisodeWriter writer;
  writer.impl_->target = std::make_unique<AtomicFile>(path);
  std::error_code copy_error;
  std::filesystem::copy_file(path, writer.impl_->target->temp_path(), std::filesystem::copy_options::overwrite_existing,
                             copy_error);
  if (copy_error) throw Error("cannot copy the store to append to it: " + copy_error.message(), {path, "", ""});
  writer.impl_->file = hdf5::open_read_write(writer.impl_->target->temp_path(), &writer.impl_->failure);
  try {
    writer.impl_->data = writer.impl_->file.openGroup("data");
    for (const auto& name : hdf5::child_names(writer.impl_->data)) {
      writer.impl_->next_index = std::max(writer.impl_->next_index, demo_index(name) + 1);
    }
  } catch (const H5::Exception& e) {
    throw Error("cannot append to store: " + e.getDetailMsg(), {path, "", "data"});
  }
  return writer;
}

std::string EpisodeWriter::add(const Episode& episode) {
  impl_->check_open();
  const std::string name = "demo_" + std::to_string(impl_->next_index);
  try {
    check_episode(episode, impl_->target->final_path());
  } catch (const Error& e) {
    // Name the demo as it would have been stored, whatever the in-memory name was.
    throw Error(e.message(), {impl_->target->final_path(), name, e.context().key});
  }
  const int64_t T = episode.length();
  try {
    H5::Group demo = impl_->data.createGroup(name);
    const EpisodeInfo& info = episode.info;
    hdf5::write_int_attr(demo, "num_samples", T);
    hdf5::write_int_attr(demo, "task_id", info.task_id);
    hdf5::write_string_attr(demo, "task_name", info.task_name);
    hdf5::write_string_attr(demo, "instruction", info.instruction);
    hdf5::write_int_attr(demo, "success", info.success ? 1 : 0);
    hdf5::write_string_attr(demo, "source", source_name(info.source));
    hdf5::write_int_attr(demo, "round", info.round);
    hdf5::write_int_attr(demo, "seed", info.seed);
    hdf5::write_int_attr(demo, "init_state", info.init_state);
    hdf5::write_int_attr(demo, "step_limit", info.step_limit);
    hdf5::write_int_attr(demo, "num_phases", info.num_phases);
    if (!info.origin_file.empty()) hdf5::write_string_attr(demo, "origin_file", info.origin_file);
    if (!info.origin_demo.empty()) hdf5::write_string_attr(demo, "origin_demo", info.origin_demo);
    hdf5::write_float_array(demo, "actions", episode.actions);
    H5::Group obs = demo.createGroup("obs");
    for (const auto& [key, array] : episode.float_obs) hdf5::write_float_array(obs, key, array);
    for (const auto& [key, array] : episode.image_obs) {
      hdf5::write_u8_array(obs, key, array, kImageChunkFrames, kImageDeflateLevel);
    }
    hdf5::write_i16_vector(demo, "phase", episode.phase);
    hdf5::write_float_vector(demo, "progress", episode.progress);
    if (!episode.progress_external.empty()) {
      hdf5::write_float_vector(demo, "progress_external", episode.progress_external);
    }
    // robomimic's sparse reward conventions, so its tools read our files unchanged.
    std::vector<float> rewards(static_cast<size_t>(T), 0.0f);
    std::vector<uint8_t> dones(static_cast<size_t>(T), 0);
    dones.back() = 1;
    if (info.success) rewards.back() = 1.0f;
    hdf5::write_float_vector(demo, "rewards", rewards);
    hdf5::write_u8_vector(demo, "dones", dones);
  } catch (const H5::Exception& e) {
    impl_->check_written();
    throw Error("cannot write episode: " + e.getDetailMsg(), {impl_->target->final_path(), name, ""});
  } catch (const Error&) {
    impl_->check_written();
    throw;
  }
  // Checked once an episode: after a failure the driver holds what is written in memory
  // (hdf5_write_driver.h), and this bounds that to one episode.
  impl_->check_written();
  impl_->next_index += 1;
  return name;
}

void EpisodeWriter::set_mask(const std::string& mask_name, const std::vector<std::string>& demo_names) {
  impl_->check_open();
  try {
    H5::Group mask =
        hdf5::has_child(impl_->file, "mask") ? impl_->file.openGroup("mask") : impl_->file.createGroup("mask");
    hdf5::write_string_list(mask, mask_name, demo_names);
  } catch (const H5::Exception& e) {
    impl_->check_written();
    throw Error("cannot write mask: " + e.getDetailMsg(), {impl_->target->final_path(), "", "mask/" + mask_name});
  } catch (const Error&) {
    impl_->check_written();
    throw;
  }
  impl_->check_written();
}

void EpisodeWriter::set_env_args(const std::string& env_args_json) {
  impl_->check_open();
  try {
    hdf5::write_string_attr(impl_->data, "env_args", env_args_json);
  } catch (const Error&) {
    impl_->check_written();
    throw;
  }
  impl_->check_written();
}

void EpisodeWriter::commit() {
  impl_->check_open();
  int64_t total = 0;
  try {
    for (const auto& name : hdf5::child_names(impl_->data)) {
      H5::Group demo = impl_->data.openGroup(name);
      total += hdf5::read_int_attr(demo, "num_samples").value_or(0);
    }
    hdf5::write_int_attr(impl_->data, "total", total);
    // Closing flushes the metadata: a full disk shows here, before the rename.
    impl_->data.close();
    impl_->file.close();
  } catch (const H5::Exception& e) {
    impl_->check_written();
    throw Error("cannot finish writing the store: " + e.getDetailMsg(), {impl_->target->final_path(), "", ""});
  } catch (const Error&) {
    impl_->check_written();
    throw;
  }
  // Most of the metadata reaches the disk only now, as the file is closed.
  impl_->check_written();
  impl_->target->commit();
  impl_->committed = true;
}

// ---------------------------------------------------------------- whole datasets

Dataset load_dataset(const std::string& path, const ReadOptions& options) {
  EpisodeReader reader(path);
  Dataset dataset;
  dataset.info = reader.dataset_info();
  for (const auto& info : reader.episodes()) dataset.episodes.push_back(reader.read(info.name, options));
  return dataset;
}

void save_dataset(const std::string& path, const Dataset& dataset) {
  EpisodeWriter writer = EpisodeWriter::create(path, dataset.info.env_args);
  std::map<std::string, std::string> renamed;
  for (const auto& episode : dataset.episodes) renamed[episode.info.name] = writer.add(episode);
  for (const auto& [mask_name, names] : dataset.info.masks) {
    std::vector<std::string> mapped;
    for (const auto& n : names) {
      auto it = renamed.find(n);
      if (it != renamed.end()) mapped.push_back(it->second);
    }
    writer.set_mask(mask_name, mapped);
  }
  writer.commit();
}

}  // namespace pace

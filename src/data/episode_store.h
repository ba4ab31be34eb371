#pragma once
// The HDF5 episode store, in the robomimic / LIBERO layout:
//
//   /data                 attrs: total (frames), env_args (JSON), pace_format (1)
//   /data/demo_<i>        attrs: num_samples, task_id, task_name, instruction, success,
//                                source, round, seed, init_state, step_limit, num_phases
//     actions [T,7] f32, obs/<key> [T,...] (f32, or u8 HWC images chunked + deflated),
//     phase [T] i16, progress [T] f32, progress_external [T] f32 (optional),
//     rewards [T] f32 and dones [T] u8 (robomimic's conventions: 1 only at the last step)
//   /mask/train, /mask/valid   fixed-length byte strings of demo names
//
// Readers open the file once and read one episode at a time; listing episodes reads only
// attributes. Writers work on a temporary copy and rename it over the target on commit(),
// so a failed write or append leaves the existing file exactly as it was.
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "data/episode.h"

namespace pace {

struct ObsKeyInfo {
  std::string key;             // e.g. "state", "agentview_rgb"
  std::vector<int64_t> shape;  // per frame, i.e. without the time dimension
  bool is_image = false;       // uint8 data
};

struct ReadOptions {
  bool images = true;  // false skips obs/*_rgb entirely (nothing is read from disk)
  // When non-empty, only these observation keys are read.
  std::set<std::string> only_obs_keys;
};

class EpisodeReader {
 public:
  explicit EpisodeReader(const std::string& path);  // throws pace::Error on a bad file
  ~EpisodeReader();
  EpisodeReader(EpisodeReader&&) noexcept;
  EpisodeReader& operator=(EpisodeReader&&) noexcept;

  const std::string& path() const;
  const std::vector<EpisodeInfo>& episodes() const;  // in demo index order
  const DatasetInfo& dataset_info() const;
  // Observation keys and per-frame shapes of one episode, from dataset headers only.
  std::vector<ObsKeyInfo> obs_keys(const std::string& episode_name) const;
  Episode read(const std::string& episode_name, const ReadOptions& options = {}) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class EpisodeWriter {
 public:
  // Starts a new file at `path` (replacing it only on commit()).
  static EpisodeWriter create(const std::string& path, const std::string& env_args = "{}");
  // Starts an append to an existing store: new demos get the next free indices.
  static EpisodeWriter append(const std::string& path);
  ~EpisodeWriter();  // without commit(), discards everything: the target is untouched
  EpisodeWriter(EpisodeWriter&&) noexcept;
  EpisodeWriter& operator=(EpisodeWriter&&) noexcept;

  // Validates and writes one episode; returns the demo name it was stored under.
  // The episode's info.name is ignored; names are always demo_<next index>.
  std::string add(const Episode& episode);
  // Replaces a mask list (e.g. "train", "valid").
  void set_mask(const std::string& mask_name, const std::vector<std::string>& demo_names);
  void set_env_args(const std::string& env_args_json);
  void commit();

 private:
  EpisodeWriter();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Convenience wrappers.
Dataset load_dataset(const std::string& path, const ReadOptions& options = {});
// Writes a whole dataset as a new file; masks from dataset.info are kept (demo names are
// remapped if the episodes' names differ from demo_<i>).
void save_dataset(const std::string& path, const Dataset& dataset);

// Throws a pace::Error naming the episode and key on the first violated invariant:
// T > 0, every per-frame array has T rows, actions [T,7], finite floats, phase >= -1,
// progress in [0,1] or NaN, images uint8 [T,H,W,3].
void check_episode(const Episode& episode, const std::string& file = "");

}  // namespace pace

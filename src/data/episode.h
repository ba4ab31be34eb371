#pragma once
// The columnar episode and dataset model (design doc, "Data"). Field names are those of
// the HDF5 store: `actions`, `obs/<key>`, `phase`, `progress`, plus attributes.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "data/nd_array.h"

namespace pace {

enum class EpisodeSource { kDemo, kRollout, kCorrection };
std::string source_name(EpisodeSource source);
// Parses "demo", "rollout" or "correction"; anything else is a pace::Error.
EpisodeSource parse_source(const std::string& name);

// Observation keys with a fixed meaning. Others (e.g. LIBERO's `ee_states`) are kept as-is.
inline constexpr const char* kObsState = "state";
inline constexpr const char* kObsProprio = "proprio";
inline constexpr const char* kObsFeatures = "features";
inline constexpr const char* kObsAgentviewRgb = "agentview_rgb";
inline constexpr const char* kObsEyeInHandRgb = "eye_in_hand_rgb";
inline constexpr int64_t kActionDim = 7;

// Everything about an episode that lives in attributes: what metadata queries read without
// touching any per-frame data.
struct EpisodeInfo {
  std::string name;  // "demo_<i>" inside the store
  int64_t num_samples = 0;  // T
  int64_t task_id = -1;
  std::string task_name;
  std::string instruction;
  bool success = false;
  EpisodeSource source = EpisodeSource::kDemo;
  int64_t round = 0;
  int64_t seed = 0;
  int64_t init_state = -1;  // index into the task's initial states, -1 unknown
  int64_t step_limit = 0;   // the task's step limit, 0 unknown (C_fail's default)
  int64_t num_phases = 0;   // phases of the task, 0 unknown
  // Where an imported episode came from (input file name and its demo name there), so that
  // labels written under our demo names map back to the user's own; empty when not imported.
  std::string origin_file;
  std::string origin_demo;
};

struct Episode {
  EpisodeInfo info;
  NdArray<float> actions;                             // [T, 7]
  std::map<std::string, NdArray<float>> float_obs;    // obs/state [T,S], obs/proprio [T,P], ...
  std::map<std::string, NdArray<uint8_t>> image_obs;  // obs/*_rgb [T,H,W,3] uint8
  std::vector<int16_t> phase;                         // [T], -1 unknown
  std::vector<float> progress;                        // [T] in [0,1], NaN unknown
  // [T] or empty: a progress estimate from outside the timeline (the paper's VLM estimate,
  // here a task's privileged estimate) used for the final incomplete phase of a failure.
  std::vector<float> progress_external;

  int64_t length() const { return info.num_samples; }
  bool has_obs(const std::string& key) const {
    return float_obs.count(key) != 0 || image_obs.count(key) != 0;
  }
};

// File-level facts of a store.
struct DatasetInfo {
  std::string env_args = "{}";  // JSON, as robomimic / LIBERO keep it
  std::map<std::string, std::vector<std::string>> masks;  // mask/train, mask/valid, ...
};

struct Dataset {
  DatasetInfo info;
  std::vector<Episode> episodes;
  int64_t total_frames() const {
    int64_t total = 0;
    for (const auto& e : episodes) total += e.length();
    return total;
  }
};

}  // namespace pace

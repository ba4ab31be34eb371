#pragma once
// What `pace data inspect` reports: counts, tasks with success rates, sources, observation
// keys and shapes, phase coverage. Reads attributes and the small per-frame columns
// (phase), never images.
#include <map>
#include <string>
#include <vector>

#include "data/episode_store.h"

namespace pace {

struct TaskSummary {
  int64_t task_id = -1;
  std::string task_name;
  std::string instruction;
  int64_t episodes = 0;
  int64_t successes = 0;
  int64_t frames = 0;
  double success_rate() const { return episodes ? static_cast<double>(successes) / episodes : 0.0; }
};

struct DatasetSummary {
  std::string path;
  int64_t episodes = 0;
  int64_t frames = 0;
  int64_t successes = 0;
  std::vector<TaskSummary> tasks;              // by task_id
  std::map<std::string, int64_t> sources;      // demo / rollout / correction -> episodes
  std::map<int64_t, int64_t> rounds;           // round -> episodes
  std::vector<ObsKeyInfo> obs_keys;            // of the first episode
  int64_t frames_with_phase = 0;               // phase >= 0
  int64_t frames_with_progress = 0;            // progress not NaN
  std::map<std::string, int64_t> mask_sizes;   // mask/train, mask/valid
  std::string to_json() const;
  std::string to_text() const;
};

DatasetSummary summarize_store(const std::string& path);

}  // namespace pace

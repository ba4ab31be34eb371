#pragma once
// What `pace data inspect` reports: counts, tasks with success rates, sources, observation
// keys and shapes, phase coverage. Reads attributes and the small per-frame columns
// (phase), never images. With episodes, one line per episode: name, origin (FILE:DEMO),
// task, frames, outcome, source, round, frames with a phase label.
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

struct EpisodeSummary {
  EpisodeInfo info;
  int64_t frames_with_phase = 0;
  std::string origin() const;  // "FILE:DEMO" of an imported episode, else ""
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
  std::vector<EpisodeSummary> episode_list;    // in store order
  // with_episodes adds the episode list ("episodes_list" in JSON, a table in text).
  std::string to_json(bool with_episodes = false) const;
  std::string to_text(bool with_episodes = false) const;
};

DatasetSummary summarize_store(const std::string& path);

}  // namespace pace

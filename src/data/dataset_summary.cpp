#include "data/dataset_summary.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "data/hdf5_io.h"

namespace pace {

std::string EpisodeSummary::origin() const {
  return info.origin_file.empty() ? "" : info.origin_file + ":" + info.origin_demo;
}

DatasetSummary summarize_store(const std::string& path) {
  EpisodeReader reader(path);
  DatasetSummary summary;
  summary.path = path;
  std::map<int64_t, TaskSummary> tasks;
  ReadOptions phase_only;
  phase_only.images = false;
  phase_only.only_obs_keys = {"__none__"};  // skip every observation: phase/progress only
  for (const auto& info : reader.episodes()) {
    summary.episodes += 1;
    summary.frames += info.num_samples;
    summary.successes += info.success ? 1 : 0;
    TaskSummary& task = tasks[info.task_id];
    task.task_id = info.task_id;
    task.task_name = info.task_name;
    task.instruction = info.instruction;
    task.episodes += 1;
    task.successes += info.success ? 1 : 0;
    task.frames += info.num_samples;
    summary.sources[source_name(info.source)] += 1;
    summary.rounds[info.round] += 1;
    Episode episode = reader.read(info.name, phase_only);
    EpisodeSummary one{info, 0};
    for (int16_t p : episode.phase) one.frames_with_phase += p >= 0 ? 1 : 0;
    summary.frames_with_phase += one.frames_with_phase;
    summary.episode_list.push_back(std::move(one));
    for (float p : episode.progress) summary.frames_with_progress += std::isnan(p) ? 0 : 1;
  }
  for (auto& [id, task] : tasks) summary.tasks.push_back(task);
  if (!reader.episodes().empty()) summary.obs_keys = reader.obs_keys(reader.episodes().front().name);
  for (const auto& [name, members] : reader.dataset_info().masks)
    summary.mask_sizes[name] = static_cast<int64_t>(members.size());
  return summary;
}

std::string DatasetSummary::to_json(bool with_episodes) const {
  nlohmann::json j;
  j["path"] = path;
  j["episodes"] = episodes;
  j["frames"] = frames;
  j["success_rate"] = episodes ? static_cast<double>(successes) / episodes : 0.0;
  j["tasks"] = nlohmann::json::array();
  for (const auto& t : tasks) {
    j["tasks"].push_back({{"task_id", t.task_id},
                          {"task_name", t.task_name},
                          {"instruction", t.instruction},
                          {"episodes", t.episodes},
                          {"successes", t.successes},
                          {"frames", t.frames},
                          {"success_rate", t.success_rate()}});
  }
  j["sources"] = sources;
  j["rounds"] = nlohmann::json::object();
  for (const auto& [r, n] : rounds) j["rounds"][std::to_string(r)] = n;
  j["obs"] = nlohmann::json::array();
  for (const auto& k : obs_keys) j["obs"].push_back({{"key", k.key}, {"shape", k.shape}, {"image", k.is_image}});
  j["phase_coverage"] = frames ? static_cast<double>(frames_with_phase) / frames : 0.0;
  j["progress_coverage"] = frames ? static_cast<double>(frames_with_progress) / frames : 0.0;
  j["masks"] = mask_sizes;
  if (with_episodes) {
    j["episodes_list"] = nlohmann::json::array();
    for (const auto& e : episode_list) {
      j["episodes_list"].push_back({{"name", e.info.name},
                                    {"origin", e.origin()},
                                    {"origin_file", e.info.origin_file},
                                    {"origin_demo", e.info.origin_demo},
                                    {"task_id", e.info.task_id},
                                    {"frames", e.info.num_samples},
                                    {"success", e.info.success},
                                    {"source", source_name(e.info.source)},
                                    {"round", e.info.round},
                                    {"frames_with_phase", e.frames_with_phase}});
    }
  }
  return j.dump(2);
}

std::string DatasetSummary::to_text(bool with_episodes) const {
  std::ostringstream out;
  char line[512];
  out << path << "\n";
  std::snprintf(line, sizeof line, "  %lld episodes, %lld frames, success rate %.1f%%\n",
                static_cast<long long>(episodes), static_cast<long long>(frames),
                episodes ? 100.0 * successes / episodes : 0.0);
  out << line;
  out << "  sources:";
  for (const auto& [s, n] : sources) out << " " << s << "=" << n;
  out << "\n  rounds:";
  for (const auto& [r, n] : rounds) out << " " << r << "=" << n;
  out << "\n  tasks:\n";
  for (const auto& t : tasks) {
    std::snprintf(line, sizeof line, "    %3lld %-36s %4lld episodes %7lld frames  SR %5.1f%%\n",
                  static_cast<long long>(t.task_id), t.task_name.empty() ? "(unnamed)" : t.task_name.c_str(),
                  static_cast<long long>(t.episodes), static_cast<long long>(t.frames), 100.0 * t.success_rate());
    out << line;
    // The instruction is what a language-conditioned policy reads: shown in full, quoted.
    if (!t.instruction.empty()) out << "        \"" << t.instruction << "\"\n";
  }
  out << "  observations:\n";
  for (const auto& k : obs_keys) {
    out << "    obs/" << k.key << " " << shape_to_string(k.shape) << (k.is_image ? " uint8 image" : " float32") << "\n";
  }
  std::snprintf(line, sizeof line, "  phase coverage %.1f%%, progress coverage %.1f%%\n",
                frames ? 100.0 * frames_with_phase / frames : 0.0,
                frames ? 100.0 * frames_with_progress / frames : 0.0);
  out << line;
  if (!mask_sizes.empty()) {
    out << "  masks:";
    for (const auto& [m, n] : mask_sizes) out << " " << m << "=" << n;
    out << "\n";
  }
  if (with_episodes) {
    size_t width = 6;  // "origin"
    for (const auto& e : episode_list) width = std::max(width, e.origin().size());
    std::snprintf(line, sizeof line, "  episodes:\n    %-10s %-*s %4s %7s %-8s %-10s %5s %7s\n", "name",
                  static_cast<int>(width), "origin", "task", "frames", "outcome", "source", "round", "phased");
    out << line;
    for (const auto& e : episode_list) {
      const std::string origin = e.origin().empty() ? "-" : e.origin();
      std::snprintf(line, sizeof line, "    %-10s %-*s %4lld %7lld %-8s %-10s %5lld %7lld\n", e.info.name.c_str(),
                    static_cast<int>(width), origin.c_str(), static_cast<long long>(e.info.task_id),
                    static_cast<long long>(e.info.num_samples), e.info.success ? "success" : "failure",
                    source_name(e.info.source).c_str(), static_cast<long long>(e.info.round),
                    static_cast<long long>(e.frames_with_phase));
      out << line;
    }
  }
  return out.str();
}

}  // namespace pace

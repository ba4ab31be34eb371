#pragma once
// The evaluation record of one policy (eval.json): per task, the success of every trial on
// the fixed ordered evaluation states and the episode lengths. SR is per task; Avg SR is the
// mean over tasks (each task counts once, as the paper averages over tasks); AvgT is the mean
// length of the successful episodes, pooled over tasks (NaN when none succeeded). Torch-free.
#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace pace::loop {

struct TaskEval {
  std::string name;
  std::vector<int> success;      // 0/1 per trial, in evaluation-state order
  std::vector<int64_t> length;   // frames per trial
  double sr = 0.0;
  double avg_t = 0.0;            // NaN without a success
};

struct EvalRecord {
  std::string method;
  int64_t seed = 0;
  int64_t round = 0;
  std::string objective;  // of the evaluated policy
  std::string guidance;   // the rule it ran with
  std::map<int64_t, TaskEval> tasks;
  double avg_sr = 0.0;
  double avg_t = 0.0;

  void finalize();  // fills sr, avg_t from the trials
  nlohmann::json to_json() const;
  static EvalRecord from_json(const nlohmann::json& j, const std::string& file = "");
  static EvalRecord load(const std::string& path);
};

}  // namespace pace::loop

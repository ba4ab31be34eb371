// eval.json: see loop_eval.h.
#include "loop/loop_eval.h"

#include <cmath>

#include "core/atomic_file.h"
#include "core/error.h"

namespace pace::loop {

namespace {
nlohmann::json number_or_null(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); }
}  // namespace

void EvalRecord::finalize() {
  double sr_sum = 0.0, t_sum = 0.0;
  int64_t t_n = 0;
  for (auto& [id, t] : tasks) {
    int64_t succ = 0, len = 0;
    for (size_t i = 0; i < t.success.size(); ++i) {
      if (t.success[i]) {
        ++succ;
        len += t.length[i];
      }
    }
    t.sr = t.success.empty() ? 0.0 : static_cast<double>(succ) / t.success.size();
    t.avg_t = succ > 0 ? static_cast<double>(len) / succ : std::nan("");
    sr_sum += t.sr;
    t_sum += len;
    t_n += succ;
  }
  avg_sr = tasks.empty() ? 0.0 : sr_sum / tasks.size();
  avg_t = t_n > 0 ? t_sum / t_n : std::nan("");
}

nlohmann::json EvalRecord::to_json() const {
  nlohmann::json j = {{"method", method}, {"seed", seed},           {"round", round},
                      {"objective", objective}, {"guidance", guidance}, {"avg_sr", avg_sr},
                      {"avg_t", number_or_null(avg_t)}};
  nlohmann::json ts = nlohmann::json::object();
  for (const auto& [id, t] : tasks) {
    ts[std::to_string(id)] = {{"name", t.name},   {"success", t.success}, {"length", t.length},
                              {"sr", t.sr},       {"avg_t", number_or_null(t.avg_t)}};
  }
  j["tasks"] = ts;
  return j;
}

EvalRecord EvalRecord::from_json(const nlohmann::json& j, const std::string& file) {
  try {
    EvalRecord r;
    r.method = j.at("method").get<std::string>();
    r.seed = j.at("seed").get<int64_t>();
    r.round = j.at("round").get<int64_t>();
    r.objective = j.at("objective").get<std::string>();
    r.guidance = j.at("guidance").get<std::string>();
    for (const auto& [key, t] : j.at("tasks").items()) {
      TaskEval& e = r.tasks[std::stoll(key)];
      e.name = t.at("name").get<std::string>();
      e.success = t.at("success").get<std::vector<int>>();
      e.length = t.at("length").get<std::vector<int64_t>>();
      if (e.success.size() != e.length.size()) throw Error("success and length differ in size", {file, "", "tasks." + key});
    }
    r.finalize();
    return r;
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("bad evaluation record: ") + e.what(), {file, "", ""});
  }
}

EvalRecord EvalRecord::load(const std::string& path) {
  try {
    return from_json(nlohmann::json::parse(read_text_file(path)), path);
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("bad JSON: ") + e.what(), {path, "", ""});
  }
}

}  // namespace pace::loop

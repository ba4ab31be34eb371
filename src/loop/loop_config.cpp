// LoopConfig: the TOML overlay of the iterative loop (see loop_config.h).
#include "loop/loop_config.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "core/error.h"
#include "data/episode.h"
#include "loop/methods.h"
#include "sim/tasks/tasks.h"

namespace pace::loop {

namespace {

[[noreturn]] void fail(const ConfigDocument& doc, const std::string& key, const std::string& why) {
  throw Error(why, {doc.file(), "", key});
}

// `section.key` = "all" or a task list (sim::parse_task_list); a bad entry names the key.
std::vector<int64_t> read_task_list(ConfigSection& s, const ConfigDocument& doc, const std::string& key) {
  std::string tasks = "all";
  s.read(key, tasks);
  try {
    return sim::parse_task_list(tasks);
  } catch (const Error& e) {
    fail(doc, s.path() + "." + key, e.message());
  }
}

}  // namespace

void check_method(const std::string& method, const std::string& key) { method_spec(method, key); }

bool is_privileged_obs_key(const std::string& key) { return key == kObsState; }

namespace {
bool has_key(const std::vector<std::string>& keys, const std::string& key) {
  return std::find(keys.begin(), keys.end(), key) != keys.end();
}
}  // namespace

bool LoopConfig::critic_reads_features() const { return has_key(observations.critic, kObsFeatures); }
bool LoopConfig::policy_reads(const std::string& key) const { return has_key(observations.policy, key); }
bool LoopConfig::render_agentview() const {
  return critic_reads_features() || has_key(observations.critic, kObsAgentviewRgb) ||
         has_key(observations.policy, kObsAgentviewRgb);
}
bool LoopConfig::render_eye_in_hand() const {
  return has_key(observations.critic, kObsEyeInHandRgb) || has_key(observations.policy, kObsEyeInHandRgb);
}

std::vector<std::string> parse_method_list(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  std::string item;
  std::set<std::string> seen;
  while (std::getline(ss, item, ',')) {
    if (item.empty()) continue;
    check_method(item, "--methods");
    if (seen.insert(item).second) out.push_back(item);
  }
  if (out.empty()) throw Error("no method given", {"", "", "--methods"});
  return out;
}

std::vector<int64_t> parse_seed_list(const std::string& text, const std::string& key) {
  std::set<int64_t> seeds;
  std::stringstream ss(text);
  std::string item;
  const auto number = [&](const std::string& t) {
    size_t used = 0;
    long long v = -1;
    try {
      v = std::stoll(t, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != t.size() || v < 0)
      throw Error("'" + t + "' is not a seed (a non-negative integer) in '" + text + "'", {"", "", key});
    return static_cast<int64_t>(v);
  };
  while (std::getline(ss, item, ',')) {
    if (item.empty()) continue;
    const size_t dash = item.find('-', 1);
    if (dash == std::string::npos) {
      seeds.insert(number(item));
      continue;
    }
    const int64_t lo = number(item.substr(0, dash)), hi = number(item.substr(dash + 1));
    if (hi < lo) throw Error("the seed range " + item + " is empty", {"", "", key});
    for (int64_t s = lo; s <= hi; ++s) seeds.insert(s);
  }
  if (seeds.empty()) throw Error("no seed given in '" + text + "'", {"", "", key});
  return {seeds.begin(), seeds.end()};
}

std::string config_hash(const std::string& text) {
  uint64_t h = 14695981039346656037ull;  // FNV-1a 64 offset basis
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

int64_t LoopConfig::rollout_first_state(int round) const {
  return sim.demos_per_task + static_cast<int64_t>(round - 1) * sim.rollouts_per_task;
}

// A section of the file through a settings struct's fields() (core/config_fields.h); its
// unknown keys are errors (ConfigSection::finish).
template <class Settings>
void overlay_section(ConfigDocument& doc, const char* name, Settings& settings) {
  ConfigSection s = doc.section(name);
  config_fields::TomlOverlay overlay(s);
  settings.fields(overlay);
  s.finish();
}

LoopConfig LoopConfig::from_document(ConfigDocument& doc) {
  LoopConfig c;
  overlay_section(doc, "run", c.run);
  if (c.run.seeds.empty()) fail(doc, "run.seeds", "needs at least one seed");
  std::set<int64_t> seen;
  for (int64_t seed : c.run.seeds) {
    if (seed < 0) fail(doc, "run.seeds", "seeds must be non-negative, got " + std::to_string(seed));
    if (!seen.insert(seed).second) fail(doc, "run.seeds", "seed " + std::to_string(seed) + " appears twice");
  }
  if (c.run.methods.empty()) fail(doc, "run.methods", "needs at least one method");
  for (const auto& m : c.run.methods) {
    try {
      check_method(m, "run.methods");
    } catch (const Error& e) {
      fail(doc, "run.methods", e.message());
    }
  }
  {
    ConfigSection s = doc.section("sim");
    c.sim.task_ids = read_task_list(s, doc, "tasks");
    config_fields::TomlOverlay overlay(s);
    c.sim.fields(overlay);
    s.finish();
  }
  overlay_section(doc, "credit_eval", c.credit_eval);
  {
    ConfigSection s = doc.section("pretrain");
    c.pretrain.task_ids = read_task_list(s, doc, "tasks");
    config_fields::TomlOverlay overlay(s);
    c.pretrain.fields(overlay);
    s.finish();
  }
  overlay_section(doc, "observations", c.observations);
  {
    ConfigSection s = doc.section("features");
    config_fields::TomlOverlay overlay(s);
    c.features.fields(overlay);
    c.features.encoder.overlay(s);
    s.finish();
  }
  {
    ConfigSection s = doc.section("critic");
    c.critic.overlay(s);
  }
  {
    ConfigSection s = doc.section("credit");
    c.credit.overlay(s);
  }
  {
    ConfigSection s = doc.section("policy");
    c.policy.overlay(s);
  }
  // The encoders' keys come from [observations] only: one place that says what each model sees.
  if (!c.critic.encoder.obs_keys.empty()) fail(doc, "critic.obs_keys", "set the critic's keys in [observations] critic");
  if (!c.policy.encoder.obs_keys.empty()) fail(doc, "policy.obs_keys", "set the policy's keys in [observations] policy");
  c.critic.encoder.obs_keys = c.observations.critic;
  c.policy.encoder.obs_keys = c.observations.policy;
  overlay_section(doc, "router", c.router);
  overlay_section(doc, "eval", c.eval);
  // H.264's 4:2:0 chroma needs even sizes; the renderer stops at 512.
  if (c.eval.video_size % 2 || c.eval.video_size > 512) {
    throw Error("must be even and at most 512, got " + std::to_string(c.eval.video_size),
                {doc.file(), "", "eval.video_size"});
  }
  overlay_section(doc, "study", c.study);
  doc.finish();
  try {
    c.validate();
  } catch (const Error& e) {
    throw Error(e.message(), {doc.file(), "", e.context().key});
  }
  return c;
}

void LoopConfig::validate_study() const {
  const int64_t lo = study.first_state, hi = study.first_state + study.states_per_task;
  struct Range {
    std::string name;
    int64_t begin, end;
  };
  std::vector<Range> used = {
      {"the training states", 0, rollout_first_state(run.rounds + 1)},
      {"the validation states", kValidFirstState, kValidFirstState + sim.valid_demos_per_task},
      {"the evaluation states", eval.first_state, eval.first_state + eval.states_per_task}};
  const int64_t policy_corpus = pretrain.enabled ? pretrain.episodes_per_task : 0;
  const int64_t encoder_corpus = critic_reads_features() ? features.episodes_per_task : 0;
  if (std::max(policy_corpus, encoder_corpus) > 0) {
    used.push_back({"the pretraining states", pretrain.first_state,
                    pretrain.first_state + std::max(policy_corpus, encoder_corpus)});
  }
  for (const Range& r : used) {
    if (lo < r.end && r.begin < hi) {
      throw Error("development states " + std::to_string(lo) + ".." + std::to_string(hi - 1) + " overlap " + r.name +
                      " " + std::to_string(r.begin) + ".." + std::to_string(r.end - 1),
                  {"", "", "study.first_state"});
    }
  }
}

bool CreditEvalSettings::checks(const std::string& method) const {
  return enabled && (methods.empty() || std::find(methods.begin(), methods.end(), method) != methods.end());
}

LoopConfig LoopConfig::from_file(const std::string& path) {
  ConfigDocument doc = ConfigDocument::from_file(path);
  return from_document(doc);
}

LoopConfig LoopConfig::from_string(const std::string& text, const std::string& name) {
  ConfigDocument doc = ConfigDocument::from_string(text, name);
  return from_document(doc);
}

void LoopConfig::validate() const {
  if (run.rounds < 0) throw Error("must be non-negative", {"", "", "run.rounds"});
  // Training states (demos, then every round's rollouts) must stay below the validation
  // states, which stay below the evaluation states: the sets are disjoint by construction.
  const int64_t last_training = rollout_first_state(run.rounds + 1);
  if (last_training > kValidFirstState) {
    throw Error("demos_per_task + rounds * rollouts_per_task = " + std::to_string(last_training) +
                    " training initial states overlap the validation states from " + std::to_string(kValidFirstState),
                {"", "", "sim.rollouts_per_task"});
  }
  if (kValidFirstState + sim.valid_demos_per_task > eval.first_state) {
    throw Error("evaluation states must start at or after " +
                    std::to_string(kValidFirstState + sim.valid_demos_per_task) + " (validation states)",
                {"", "", "eval.first_state"});
  }
  if (pretrain.enabled || critic_reads_features()) {
    if (pretrain.episodes_per_task < 1)
      throw Error("needs at least one episode per task", {"", "", "pretrain.episodes_per_task"});
    if (pretrain.steps < 1) throw Error("needs at least one optimiser step", {"", "", "pretrain.steps"});
    // The corpora's initial states (the policy's and the visual encoder's, both from
    // pretrain.first_state) must miss every other set: training (demos and rollouts, below
    // the validation states), validation, and evaluation.
    const int64_t policy_corpus = pretrain.enabled ? pretrain.episodes_per_task : 0;
    const int64_t encoder_corpus = critic_reads_features() ? features.episodes_per_task : 0;
    const int64_t lo = pretrain.first_state, hi = pretrain.first_state + std::max(policy_corpus, encoder_corpus);
    const auto overlaps = [&](int64_t a, int64_t b) { return lo < b && a < hi; };
    const int64_t valid_end = kValidFirstState + sim.valid_demos_per_task;
    const int64_t eval_end = eval.first_state + eval.states_per_task;
    std::string clash;
    if (overlaps(0, kValidFirstState)) clash = "the training states 0.." + std::to_string(kValidFirstState - 1);
    if (overlaps(kValidFirstState, valid_end)) clash = "the validation states from " + std::to_string(kValidFirstState);
    if (overlaps(eval.first_state, eval_end)) {
      clash = "the evaluation states " + std::to_string(eval.first_state) + ".." + std::to_string(eval_end - 1);
    }
    if (!clash.empty()) {
      throw Error(
          "pretraining initial states " + std::to_string(lo) + ".." + std::to_string(hi - 1) + " overlap " + clash,
          {"", "", "pretrain.first_state"});
    }
  }
  const std::set<std::string> known = {kObsState, kObsProprio, kObsFeatures, kObsAgentviewRgb, kObsEyeInHandRgb};
  for (const auto* keys : {&observations.critic, &observations.policy}) {
    const std::string name = keys == &observations.critic ? "observations.critic" : "observations.policy";
    if (keys->empty()) throw Error("needs at least one observation key", {"", "", name});
    for (const auto& k : *keys) {
      if (!known.count(k))
        throw Error("unknown observation key '" + k + "' (valid: state, proprio, features, agentview_rgb, eye_in_hand_rgb)",
                    {"", "", name});
    }
  }
  if (has_key(observations.policy, kObsFeatures))
    throw Error("the policy cannot read features (they are made for the critic)", {"", "", "observations.policy"});
  for (const auto& k : observations.critic) {
    if (is_privileged_obs_key(k)) {
      throw Error("the critic never reads the privileged simulator state '" + k +
                      "' (paper: it only supervises the offline phase / progress heads); use features",
                  {"", "", "observations.critic"});
    }
  }
  if (observations.image_size > 128 || (critic_reads_features() && observations.image_size % 8 != 0))
    throw Error("must be at most 128 and, for features, a multiple of 8", {"", "", "observations.image_size"});
  for (const auto& m : run.methods) check_method(m, "run.methods");
  for (const auto& m : credit_eval.methods) check_method(m, "credit_eval.methods");
  critic.validate();
  policy.validate();
}

}  // namespace pace::loop

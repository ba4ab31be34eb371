#include "nn/observation_layout.h"

#include <algorithm>
#include <cctype>
#include <nlohmann/json.hpp>

#include "data/nd_array.h"

namespace pace::nn {

bool ObservationLayout::has(const std::string& key) const {
  return std::any_of(keys.begin(), keys.end(), [&](const ObsKeyInfo& k) { return k.key == key; });
}

const ObsKeyInfo& ObservationLayout::at(const std::string& key) const {
  for (const auto& k : keys) {
    if (k.key == key) return k;
  }
  throw Error("observation key not in the model's layout", {"", "", "obs/" + key});
}

std::vector<std::string> ObservationLayout::key_names() const {
  std::vector<std::string> names;
  for (const auto& k : keys) names.push_back(k.key);
  return names;
}

std::string ObservationLayout::to_json() const {
  nlohmann::json j;
  j["instruction"] = instruction;
  j["keys"] = nlohmann::json::array();
  for (const auto& k : keys) j["keys"].push_back({{"key", k.key}, {"shape", k.shape}, {"image", k.is_image}});
  return j.dump();
}

ObservationLayout ObservationLayout::from_json(const std::string& json) {
  ObservationLayout layout;
  try {
    auto j = nlohmann::json::parse(json);
    layout.instruction = j.at("instruction").get<bool>();
    for (const auto& k : j.at("keys")) {
      ObsKeyInfo info;
      info.key = k.at("key").get<std::string>();
      info.shape = k.at("shape").get<std::vector<int64_t>>();
      info.is_image = k.at("image").get<bool>();
      layout.keys.push_back(info);
    }
  } catch (const std::exception& e) {
    throw Error(std::string("invalid observation layout JSON: ") + e.what(), {"", "", "obs_layout"});
  }
  return layout;
}

ObservationLayout choose_observation_layout(const std::vector<ObsKeyInfo>& available,
                                            const std::vector<std::string>& requested, bool instruction,
                                            const ErrorContext& where) {
  ObservationLayout layout;
  layout.instruction = instruction;
  if (requested.empty()) {
    layout.keys = available;
  } else {
    for (const auto& name : requested) {
      auto it = std::find_if(available.begin(), available.end(), [&](const ObsKeyInfo& k) { return k.key == name; });
      if (it == available.end()) throw Error("requested observation key is missing", {where.file, where.episode, "obs/" + name});
      layout.keys.push_back(*it);
    }
  }
  if (layout.keys.empty() && !instruction) throw Error("no observation keys to encode", where);
  std::sort(layout.keys.begin(), layout.keys.end(), [](const ObsKeyInfo& a, const ObsKeyInfo& b) { return a.key < b.key; });
  for (const auto& k : layout.keys) {
    if (k.is_image && (k.shape.size() != 3 || k.shape[2] != 3)) {
      throw Error("image observation must be [H,W,3], got " + shape_to_string(k.shape), {where.file, where.episode, "obs/" + k.key});
    }
    if (!k.is_image && k.shape.size() != 1) {
      throw Error("vector observation must be [D], got " + shape_to_string(k.shape), {where.file, where.episode, "obs/" + k.key});
    }
  }
  return layout;
}

void check_observation_layout(const ObservationLayout& layout, const std::vector<ObsKeyInfo>& available,
                              const ErrorContext& where) {
  for (const auto& k : layout.keys) {
    auto it = std::find_if(available.begin(), available.end(), [&](const ObsKeyInfo& a) { return a.key == k.key; });
    if (it == available.end()) {
      throw Error("the model reads this observation key but the data lacks it", {where.file, where.episode, "obs/" + k.key});
    }
    if (it->shape != k.shape || it->is_image != k.is_image) {
      throw Error("observation shape " + shape_to_string(it->shape) + " does not match the model's " +
                      shape_to_string(k.shape),
                  {where.file, where.episode, "obs/" + k.key});
    }
  }
}

std::vector<int64_t> instruction_word_ids(const std::string& instruction, int64_t vocab_size, int64_t max_words) {
  if (vocab_size <= 0 || max_words <= 0) throw Error("instruction vocabulary and word count must be positive");
  std::vector<int64_t> ids(static_cast<size_t>(max_words), 0);
  int64_t n = 0;
  std::string word;
  auto flush = [&] {
    if (word.empty() || n >= max_words) {
      word.clear();
      return;
    }
    uint64_t h = 0xcbf29ce484222325ULL;  // FNV-1a offset basis
    for (unsigned char c : word) {
      h ^= c;
      h *= 0x100000001b3ULL;
    }
    ids[static_cast<size_t>(n++)] = 1 + static_cast<int64_t>(h % static_cast<uint64_t>(vocab_size));
    word.clear();
  };
  for (unsigned char c : instruction) {
    if (std::isalnum(c)) {
      word.push_back(static_cast<char>(std::tolower(c)));
    } else {
      flush();
    }
  }
  flush();
  return ids;
}

}  // namespace pace::nn

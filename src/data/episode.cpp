#include "data/episode.h"

#include "core/error.h"

namespace pace {

std::string shape_to_string(const std::vector<int64_t>& shape) {
  std::string out = "[";
  for (size_t i = 0; i < shape.size(); ++i) out += (i ? "," : "") + std::to_string(shape[i]);
  return out + "]";
}

std::string source_name(EpisodeSource source) {
  switch (source) {
    case EpisodeSource::kDemo:
      return "demo";
    case EpisodeSource::kRollout:
      return "rollout";
    case EpisodeSource::kCorrection:
      return "correction";
  }
  return "demo";
}

EpisodeSource parse_source(const std::string& name) {
  if (name == "demo") return EpisodeSource::kDemo;
  if (name == "rollout") return EpisodeSource::kRollout;
  if (name == "correction") return EpisodeSource::kCorrection;
  throw Error("unknown episode source '" + name + "' (demo, rollout, correction)", {"", "", "source"});
}

}  // namespace pace

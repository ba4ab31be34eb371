#include "credit/outcome_credit.h"

#include "core/error.h"
#include "data/episode_store.h"

namespace pace {

void use_outcome_credit(CreditLabelling& labelling, const std::string& data_path, const CreditConfig& config) {
  EpisodeReader reader(data_path);
  std::vector<EpisodeCredit> credits;
  for (const EpisodeInfo& info : reader.episodes()) {
    auto it = labelling.labels.episodes.find(info.name);
    if (it == labelling.labels.episodes.end()) throw Error("the labelling has no such episode", {data_path, info.name, ""});
    std::vector<double> credit(static_cast<size_t>(info.num_samples), info.success ? 1.0 : -1.0);
    it->second.floats["credit"] = std::vector<float>(credit.begin(), credit.end());
    credits.push_back({info.name, info, std::move(credit)});
  }
  labelling.conditions = assign_conditions(credits, config);
  for (auto& [name, l] : labelling.labels.episodes) l.ints["condition"] = labelling.conditions.condition.at(name);
  labelling.labels.string_attrs["thresholds"] = labelling.conditions.thresholds_json();
  labelling.labels.string_attrs["credit_source"] = "outcome";
}

}  // namespace pace

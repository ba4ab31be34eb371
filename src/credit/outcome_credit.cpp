#include "credit/outcome_credit.h"

#include "data/episode_store.h"

namespace pace {

void use_outcome_credit(CreditLabelling& labelling, const std::string& data_path, const CreditConfig& config) {
  EpisodeReader reader(data_path);
  std::vector<EpisodeCredit> credits;
  for (const EpisodeInfo& info : reader.episodes()) {
    credits.push_back({info.name, info, std::vector<double>(static_cast<size_t>(info.num_samples),
                                                            info.success ? 1.0 : -1.0)});
  }
  replace_credit(labelling, std::move(credits), config, "outcome", data_path);
}

}  // namespace pace

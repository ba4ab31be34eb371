// Outcome-only credit (credit/outcome_credit.h): +1 on every frame of a success, -1 of a
// failure, labelled by credit/'s rule; the critic's columns stay, the attribute says so.
#include "credit/outcome_credit.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "core/error.h"
#include "data/episode_store.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

TEST(OutcomeCredit, PlusOneOnSuccessesMinusOneOnFailuresAndTheRuleOfCreditLabels) {
  const auto dir = testing_support::scratch_dir("outcome_credit");
  const std::string path = (dir / "data.h5").string();
  std::vector<EpisodeInfo> infos;
  {
    EpisodeWriter w = EpisodeWriter::create(path);
    for (int i = 0; i < 4; ++i) {
      Episode e = testing_support::make_episode(12, i, i < 2);  // two successes, two failures
      e.info.source = EpisodeSource::kRollout;
      w.add(e);
    }
    w.commit();
    infos = EpisodeReader(path).episodes();
  }
  CreditLabelling labelling;
  for (const EpisodeInfo& info : infos) {
    labelling.labels.episodes[info.name].floats["cost_hat"] = std::vector<float>(info.num_samples, 7.0f);
  }
  CreditConfig config;
  config.rho_fail = 0.0;
  use_outcome_credit(labelling, path, config);
  EXPECT_EQ(labelling.labels.string_attrs.at("credit_source"), "outcome");
  for (const EpisodeInfo& info : infos) {
    const EpisodeLabels& l = labelling.labels.episodes.at(info.name);
    EXPECT_EQ(l.floats.at("cost_hat"), std::vector<float>(info.num_samples, 7.0f)) << "critic column changed";
    EXPECT_EQ(l.floats.at("credit"), std::vector<float>(info.num_samples, info.success ? 1.0f : -1.0f));
    // Half the frames at +1: the task's top 30% threshold is +1, its bottom 30% -1.
    const int16_t want = static_cast<int16_t>(info.success ? Condition::kPositive : Condition::kNegative);
    EXPECT_EQ(l.ints.at("condition"), std::vector<int16_t>(info.num_samples, want)) << info.name;
  }
  CreditLabelling missing;  // an episode of the store the labelling lacks: one clear error
  EXPECT_THROW(use_outcome_credit(missing, path, config), Error);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace pace

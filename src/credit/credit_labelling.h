#pragma once
// Labelling a store with a trained critic: per frame the remaining-cost target, C_raw, C_hat,
// the predicted phase and progress, the credit of eq (10) and the condition, with the
// task-wise thresholds and the settings as attributes (the labels file of README "Labels
// file"). The one implementation behind `pace credit label` and the loop's labelling step.
// Torch-free header.
//
//   Critic critic = Critic::load("critic.pt");
//   CreditLabelling l = label_episodes(critic, "critic.pt", "rollouts.h5", CreditConfig{});
//   write_labels("labels.h5", l.labels);
#include <string>
#include <vector>

#include "credit/credit_labels.h"
#include "critic/critic.h"
#include "data/labels_store.h"

namespace pace {

struct CreditLabelling {
  LabelsFile labels;       // what write_labels stores
  CreditLabels conditions;  // the conditions and thresholds (also inside `labels`)
};

// Labels every episode of the store at `data_path`. gamma and C_fail come from the critic's
// cost model; `critic_path` is recorded as an attribute. A store the critic cannot read, or a
// bad config, is a pace::Error before anything is written.
CreditLabelling label_episodes(const Critic& critic, const std::string& critic_path, const std::string& data_path,
                               const CreditConfig& config);

// The two halves of label_episodes, for labelling split over processes (credit/sharded_labelling.h):
// the per-frame columns and the credit of one episode, which depend on that episode alone,
// and the conditions, which need every episode's credit (task-wise quantiles).
struct EpisodeLabelling {
  EpisodeLabels labels;  // every column but "condition"
  EpisodeCredit credit;
};
EpisodeLabelling label_episode(const Critic& critic, const Episode& episode, const std::string& data_path,
                               const CreditConfig& config);
// The labelling of a store from its episodes' halves, in the store's order (as one process has them).
CreditLabelling assemble_labelling(std::vector<EpisodeLabelling> episodes, const Critic& critic,
                                   const std::string& critic_path, const std::string& data_path,
                                   const CreditConfig& config);

// Replaces the credit of every episode of `labelling` by `credits` (one per episode, in any
// order) and the conditions and thresholds by those credit/'s rule gives them; the other
// columns stay; the attribute credit_source names where the credit came from. The one way a
// credit that is not the critic's enters a labels file (privileged progress, outcome only).
void replace_credit(CreditLabelling& labelling, std::vector<EpisodeCredit> credits, const CreditConfig& config,
                    const std::string& credit_source, const std::string& data_path);

}  // namespace pace

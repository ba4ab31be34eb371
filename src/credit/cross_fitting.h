#pragma once
// Cross-fitted credit: every episode of a labelled store gets eq (10) from a critic that did
// not train on it. Torch-free header.
//
// Why (our addition; the paper labels with the critic it trained): the loop's critic trains on
// D_R, and Delta_R is most of D_R, so it then labels episodes it has fitted. Where the critic
// fits an episode's own realised remaining cost, eq (10)'s c + C_hat(t+H) - C_hat(t) is close to
// 0 on every frame and what is left is the fit's residual: in-sample credit says little about
// which steps did better than expected (docs/experiments.md, 2026-12-23). With k folds, fold f's
// episodes are held out of critic f's training set and labelled by critic f alone.
//
//   CrossFit fit = train_cross_fitted({"demos.h5", "rollouts.h5"}, "train.h5", critic_config, 2, "critic");
//   fit.write("critic.folds.json");            // critic.fold0.pt, critic.fold1.pt beside it
//   CreditLabelling l = label_cross_fitted(CrossFit::read("critic.folds.json"), "critic.folds.json",
//                                          "train.h5", CreditConfig{});
#include <map>
#include <string>
#include <vector>

#include "credit/credit_labelling.h"
#include "critic/critic.h"
#include "data/episode.h"

namespace pace::dist {
class ProcessGroup;
}

namespace pace {

// An episode's identity across stores (a loop's train.h5 renames the episodes it copies from
// demos.h5 and rollouts.h5): task, initial state, source, round, seed and, for an imported
// episode, its file and demo there.
std::string episode_identity(const EpisodeInfo& info);

// Folds 0..folds-1 of `episodes`, in their order: round-robin within each (task, outcome), so
// every fold holds its share of each task's successes and failures. folds >= 2.
std::vector<int> assign_folds(const std::vector<EpisodeInfo>& episodes, int folds);

// The critics of a cross-fitted labelling and which episodes each held out.
struct CrossFit {
  int folds = 0;
  std::vector<std::string> critics;    // fold f's checkpoint (a path relative to the JSON's folder)
  std::map<std::string, int> fold_of;  // episode_identity -> fold, for every episode of the target

  // The fold whose critic labels this episode; pace::Error naming `where` and the episode
  // when the cross-fit does not list it.
  int fold(const EpisodeInfo& info, const std::string& where) const;

  std::string to_json() const;
  void write(const std::string& path) const;       // atomically
  static CrossFit read(const std::string& path);   // pace::Error naming the file on a bad one
};

// Critic f's training set: `sources` without the target's fold-f episodes (matched by
// episode_identity; masks follow). An episode of the target listed twice is a pace::Error.
std::vector<CriticSource> fold_training_sources(const std::vector<CriticSource>& sources,
                                                const std::vector<EpisodeInfo>& target, const std::vector<int>& folds,
                                                int fold);

// Trains `folds` critics, critic f on `critic_stores` without the fold-f episodes of the store
// at `target_path` (seeded from config.seed and f), saves them as `<prefix>.fold<f>.pt` and
// returns the cross-fit (critics named by file name, for a JSON beside them).
CrossFit train_cross_fitted(const std::vector<std::string>& critic_stores, const std::string& target_path,
                            const CriticConfig& config, int folds, const std::string& prefix, bool progress_bar,
                            dist::ProcessGroup* group = nullptr);

// label_episodes with each episode labelled by its fold's critic (the critics must share one
// cost model); the labels record credit_cross_fit = folds. `folds_path` is the cross-fit's JSON
// (its critics are found beside it).
CreditLabelling label_cross_fitted(const CrossFit& fit, const std::string& folds_path, const std::string& data_path,
                                   const CreditConfig& config);

// The fold critics of a cross-fit, loaded, with the checkpoint path of each.
struct FoldCritics {
  std::vector<Critic> critics;
  std::vector<std::string> paths;
};
FoldCritics load_fold_critics(const CrossFit& fit, const std::string& folds_path);

}  // namespace pace

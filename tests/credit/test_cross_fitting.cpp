// Cross-fitted credit (credit/cross_fitting.h): folds balanced within each task and outcome,
// fold f's critic trained without fold f, and no frame labelled by a critic that trained on
// its episode.
#include "credit/cross_fitting.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/rng.h"
#include "critic/critic_test_data.h"
#include "data/episode_store.h"
#include "support/synthetic_episode.h"

namespace pace {
namespace {

namespace fs = std::filesystem;

EpisodeInfo info_of(int64_t task, bool success, int64_t state) {
  EpisodeInfo e;
  e.task_id = task;
  e.success = success;
  e.init_state = state;
  e.source = EpisodeSource::kRollout;
  return e;
}

TEST(CrossFitting, FoldsAreRoundRobinWithinEachTaskAndOutcome) {
  std::vector<EpisodeInfo> infos;
  for (int64_t i = 0; i < 23; ++i) infos.push_back(info_of(i % 3, i % 4 != 0, i));
  for (int folds : {2, 3}) {
    const std::vector<int> f = assign_folds(infos, folds);
    ASSERT_EQ(f.size(), infos.size());
    std::map<std::tuple<int64_t, bool, int>, int> count;
    std::map<std::pair<int64_t, bool>, int> group_size;
    for (size_t i = 0; i < infos.size(); ++i) {
      ASSERT_GE(f[i], 0);
      ASSERT_LT(f[i], folds);
      ++count[{infos[i].task_id, infos[i].success, f[i]}];
      ++group_size[{infos[i].task_id, infos[i].success}];
    }
    // Each (task, outcome) group spread as evenly as it can be: fold sizes differ by <= 1.
    for (const auto& [group, n] : group_size) {
      for (int k = 0; k < folds; ++k) {
        const int c = count[{group.first, group.second, k}];
        EXPECT_GE(c, n / folds) << "task " << group.first << " success " << group.second << " fold " << k;
        EXPECT_LE(c, (n + folds - 1) / folds);
      }
    }
  }
  EXPECT_THROW(assign_folds(infos, 1), Error);
  CreditConfig config;  // [credit] cross_fit: 0 (off) or k >= 2
  for (int k : {0, 2, 5}) {
    config.cross_fit = k;
    EXPECT_NO_THROW(validate_credit_config(config)) << k;
  }
  for (int k : {-1, 1}) {
    config.cross_fit = k;
    EXPECT_THROW(validate_credit_config(config), Error) << k;
  }
}

TEST(CrossFitting, FoldSourcesDropExactlyTheFoldsEpisodesWithTheirMasks) {
  // Two critic stores; the labelled store holds all of the first and half of the second
  // under other names (as a loop's train.h5 holds demos.h5 and rollouts.h5).
  CriticSource demos{"demos.h5", {}}, rollouts{"rollouts.h5", {}};
  std::vector<EpisodeInfo> target;
  for (int64_t i = 0; i < 6; ++i) {
    Episode e = testing_support::make_episode(5, i, true);
    e.info.name = "demo_" + std::to_string(i);
    e.info.source = EpisodeSource::kDemo;
    demos.dataset.episodes.push_back(e);
    target.push_back(e.info);
  }
  demos.dataset.info.masks["valid"] = {"demo_0", "demo_1"};
  demos.dataset.info.masks["train"] = {"demo_2", "demo_3", "demo_4", "demo_5"};
  for (int64_t i = 0; i < 8; ++i) {
    Episode e = testing_support::make_episode(5, 100 + i, i % 2 == 0);
    e.info.name = "demo_" + std::to_string(i);
    e.info.source = EpisodeSource::kRollout;
    e.info.init_state = 1000 + i;
    rollouts.dataset.episodes.push_back(e);
    if (i < 4) target.push_back(e.info);  // rollouts 4..7 are in no fold: every critic trains on them
  }
  for (size_t i = 0; i < target.size(); ++i) target[i].name = "demo_" + std::to_string(i);  // renamed copies
  const std::vector<int> folds = assign_folds(target, 2);
  std::set<std::string> all_ids;
  for (const auto& s : {demos, rollouts}) {
    for (const auto& e : s.dataset.episodes) all_ids.insert(episode_identity(e.info));
  }
  for (int f = 0; f < 2; ++f) {
    std::set<std::string> held, kept;
    for (size_t i = 0; i < target.size(); ++i) {
      if (folds[i] == f) held.insert(episode_identity(target[i]));
    }
    const std::vector<CriticSource> train = fold_training_sources({demos, rollouts}, target, folds, f);
    std::set<std::string> kept_names_demos;
    for (const auto& s : train) {
      for (const auto& e : s.dataset.episodes) {
        kept.insert(episode_identity(e.info));
        if (s.file == "demos.h5") kept_names_demos.insert(e.info.name);
      }
      for (const auto& [mask, names] : s.dataset.info.masks) {
        for (const auto& n : names) EXPECT_TRUE(kept_names_demos.count(n)) << s.file << " mask/" << mask << " keeps " << n;
      }
    }
    // Independently: what is kept is every identity minus the held-out fold, nothing else.
    std::set<std::string> want;
    for (const auto& id : all_ids) {
      if (!held.count(id)) want.insert(id);
    }
    EXPECT_EQ(kept, want) << "fold " << f;
    EXPECT_FALSE(held.empty());
  }
  // An identity listed twice cannot be cross-fitted.
  std::vector<EpisodeInfo> twice = target;
  twice.push_back(target.front());
  EXPECT_THROW(fold_training_sources({demos}, twice, assign_folds(twice, 2), 0), Error);
}

TEST(CrossFitting, NoFrameIsLabelledByACriticThatTrainedOnItsEpisode) {
  const fs::path dir = testing_support::scratch_dir("cross_fitting");
  Rng rng(5);
  const std::string critic_store = (dir / "rollouts.h5").string(), target = (dir / "train.h5").string();
  {
    EpisodeWriter all = EpisodeWriter::create(critic_store), labelled = EpisodeWriter::create(target);
    for (int64_t i = 0; i < 16; ++i) {
      Episode e = critic_test::progress_task(i % 2, i % 4 != 3, rng);
      e.info.init_state = i;
      all.add(e);
      if (i < 12) labelled.add(e);
    }
    all.commit();
    labelled.commit();
  }
  CriticConfig config = critic_test::small_config(CriticVariant::kFull);
  config.stage1_epochs = 2;
  config.stage2_epochs = 1;
  const std::string prefix = (dir / "critic").string(), folds_path = (dir / "critic.folds.json").string();
  const CrossFit fit = train_cross_fitted({critic_store}, target, config, 2, prefix, false);
  fit.write(folds_path);
  const CrossFit read = CrossFit::read(folds_path);
  EXPECT_EQ(read.fold_of, fit.fold_of);
  EXPECT_EQ(read.critics, (std::vector<std::string>{"critic.fold0.pt", "critic.fold1.pt"}));

  CreditConfig credit;
  const CreditLabelling l = label_cross_fitted(read, folds_path, target, credit);
  EXPECT_EQ(l.labels.number_attrs.at("credit_cross_fit"), 2.0);
  const FoldCritics fc = load_fold_critics(read, folds_path);
  EpisodeReader reader(target);
  ASSERT_EQ(l.labels.episodes.size(), reader.episodes().size());
  int differs = 0;
  for (const EpisodeInfo& info : reader.episodes()) {
    const int f = read.fold(info, folds_path);
    // Its fold's critic held it out of training (the fold sources test), and labelled it.
    const Episode e = reader.read(info.name, fc.critics[0].read_options());
    const CriticPrediction own = fc.critics[static_cast<size_t>(f)].predict(e);
    const CriticPrediction other = fc.critics[static_cast<size_t>(1 - f)].predict(e);
    const std::vector<float>& labelled = l.labels.episodes.at(info.name).floats.at("cost_hat");
    ASSERT_EQ(labelled.size(), own.cost_hat.size());
    for (size_t t = 0; t < labelled.size(); ++t) {
      EXPECT_FLOAT_EQ(labelled[t], static_cast<float>(own.cost_hat[t])) << info.name << " frame " << t;
    }
    differs += own.cost_hat != other.cost_hat;
  }
  EXPECT_GT(differs, 0) << "the two fold critics agree everywhere: the test cannot tell them apart";

  // A store the cross-fit was not made for: one error naming the cross-fit file.
  const std::string other_store = (dir / "other.h5").string();
  {
    EpisodeWriter w = EpisodeWriter::create(other_store);
    Episode e = critic_test::progress_task(0, true, rng);
    e.info.init_state = 999;
    w.add(e);
    w.commit();
  }
  try {
    label_cross_fitted(read, folds_path, other_store, credit);
    ADD_FAILURE() << "labelled a store the cross-fit does not list";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("critic.folds.json"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace pace

// Cross-fitted credit: see cross_fitting.h.
#include "credit/cross_fitting.h"

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <tuple>
#include <utility>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/log.h"
#include "data/episode_store.h"
#include "dist/process_group.h"

namespace pace {

namespace fs = std::filesystem;

std::string episode_identity(const EpisodeInfo& info) {
  std::string id = "task " + std::to_string(info.task_id) + ", initial state " + std::to_string(info.init_state) +
                   ", " + source_name(info.source) + " of round " + std::to_string(info.round) + ", seed " +
                   std::to_string(info.seed);
  if (!info.origin_file.empty()) id += ", " + info.origin_file + ":" + info.origin_demo;
  return id;
}

std::vector<int> assign_folds(const std::vector<EpisodeInfo>& episodes, int folds) {
  if (folds < 2) throw Error("cross-fitting needs at least 2 folds, got " + std::to_string(folds));
  std::map<std::pair<int64_t, bool>, int> seen;  // (task, success) -> episodes so far
  std::vector<int> out;
  out.reserve(episodes.size());
  for (const EpisodeInfo& e : episodes) out.push_back(seen[{e.task_id, e.success}]++ % folds);
  return out;
}

int CrossFit::fold(const EpisodeInfo& info, const std::string& where) const {
  const auto it = fold_of.find(episode_identity(info));
  if (it == fold_of.end()) {
    throw Error("the cross-fit does not list this episode (" + episode_identity(info) +
                    "): it was made for another store",
                {where, info.name, ""});
  }
  return it->second;
}

std::string CrossFit::to_json() const {
  nlohmann::json j;
  j["folds"] = folds;
  j["critics"] = critics;
  j["fold_of"] = fold_of;
  return j.dump(1);
}

void CrossFit::write(const std::string& path) const { write_text_file_atomically(path, to_json() + "\n"); }

CrossFit CrossFit::read(const std::string& path) {
  CrossFit fit;
  try {
    const nlohmann::json j = nlohmann::json::parse(read_text_file(path));
    fit.folds = j.at("folds").get<int>();
    fit.critics = j.at("critics").get<std::vector<std::string>>();
    fit.fold_of = j.at("fold_of").get<std::map<std::string, int>>();
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("not a cross-fit file: ") + e.what(), {path, "", ""});
  }
  if (fit.folds < 2 || fit.critics.size() != static_cast<size_t>(fit.folds)) {
    throw Error("a cross-fit names one critic per fold (at least 2)", {path, "", "critics"});
  }
  for (const auto& [id, f] : fit.fold_of) {
    if (f < 0 || f >= fit.folds) throw Error("fold " + std::to_string(f) + " out of range", {path, id, "fold_of"});
  }
  return fit;
}

std::vector<CriticSource> fold_training_sources(const std::vector<CriticSource>& sources,
                                                const std::vector<EpisodeInfo>& target, const std::vector<int>& folds,
                                                int fold) {
  std::set<std::string> held_out, listed;
  for (size_t i = 0; i < target.size(); ++i) {
    const std::string id = episode_identity(target[i]);
    if (!listed.insert(id).second) {
      throw Error("two episodes of the labelled store share an identity (" + id +
                      "), so cross-fitting cannot tell which one a critic trained on",
                  {"", target[i].name, ""});
    }
    if (folds.at(i) == fold) held_out.insert(id);
  }
  std::vector<CriticSource> out;
  out.reserve(sources.size());
  for (const CriticSource& s : sources) {
    CriticSource kept{s.file, {s.dataset.info, {}}};
    std::set<std::string> dropped_names;
    for (const Episode& e : s.dataset.episodes) {
      if (held_out.count(episode_identity(e.info))) {
        dropped_names.insert(e.info.name);
      } else {
        kept.dataset.episodes.push_back(e);
      }
    }
    for (auto& [mask, names] : kept.dataset.info.masks) {
      std::vector<std::string> left;
      for (const std::string& n : names) {
        if (!dropped_names.count(n)) left.push_back(n);
      }
      names = std::move(left);
    }
    if (!kept.dataset.episodes.empty()) out.push_back(std::move(kept));
  }
  return out;
}

CrossFit train_cross_fitted(const std::vector<std::string>& critic_stores, const std::string& target_path,
                            const CriticConfig& config, int folds, const std::string& prefix, bool progress_bar,
                            dist::ProcessGroup* group) {
  const std::vector<EpisodeInfo> target = EpisodeReader(target_path).episodes();
  const std::vector<int> fold_of = assign_folds(target, folds);
  const std::vector<CriticSource> sources = Critic::read_sources(critic_stores, config);
  CrossFit fit;
  fit.folds = folds;
  for (size_t i = 0; i < target.size(); ++i) fit.fold_of[episode_identity(target[i])] = fold_of[i];
  for (int f = 0; f < folds; ++f) {
    CriticConfig c = config;
    // A seed per fold, in the config's 47-bit range.
    c.seed = static_cast<int64_t>((static_cast<uint64_t>(config.seed) + 0x9E3779B97F4Aull * static_cast<uint64_t>(f + 1)) &
                                  0x7fffffffffffull);
    const std::vector<CriticSource> train = fold_training_sources(sources, target, fold_of, f);
    int64_t held = 0;
    for (int x : fold_of) held += x == f;
    log().info("cross-fit critic {} of {}: {} episodes of {} held out", f + 1, folds, held, target_path);
    const Critic critic = Critic::train(train, c, progress_bar, group);
    const std::string path = prefix + ".fold" + std::to_string(f) + ".pt";
    if (!group || group->rank() == 0) critic.save(path);
    fit.critics.push_back(fs::path(path).filename().string());
  }
  return fit;
}

FoldCritics load_fold_critics(const CrossFit& fit, const std::string& folds_path) {
  FoldCritics out;
  const fs::path dir = fs::path(folds_path).parent_path();
  for (const std::string& name : fit.critics) {
    out.paths.push_back((dir / name).string());
    out.critics.push_back(Critic::load(out.paths.back()));
  }
  const std::string costs = out.critics.at(0).cost_model().to_json();
  for (size_t f = 1; f < out.critics.size(); ++f) {
    if (out.critics[f].cost_model().to_json() != costs) {
      throw Error("the fold critics' cost models differ (gamma, C_fail): they were not trained as one cross-fit",
                  {out.paths[f], "", ""});
    }
  }
  return out;
}

CreditLabelling label_cross_fitted(const CrossFit& fit, const std::string& folds_path, const std::string& data_path,
                                   const CreditConfig& config) {
  validate_credit_config(config);
  const FoldCritics fc = load_fold_critics(fit, folds_path);
  EpisodeReader reader(data_path);
  for (const Critic& c : fc.critics) c.check_compatible(reader);
  std::vector<EpisodeLabelling> episodes;
  for (const EpisodeInfo& info : reader.episodes()) {
    const Critic& critic = fc.critics.at(static_cast<size_t>(fit.fold(info, folds_path)));
    const Episode e = reader.read(info.name, critic.read_options());
    episodes.push_back(label_episode(critic, e, data_path, config));
  }
  CreditLabelling out = assemble_labelling(std::move(episodes), fc.critics.at(0), folds_path, data_path, config);
  out.labels.number_attrs["credit_cross_fit"] = fit.folds;
  return out;
}

}  // namespace pace

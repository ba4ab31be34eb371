// Labelling split over ranks: see sharded_labelling.h.
#include "credit/sharded_labelling.h"

#include <map>
#include <vector>

#include "core/error.h"
#include "data/episode_store.h"
#include "dist/environment.h"
#include "dist/packed_bytes.h"
#include "dist/process_group.h"

namespace pace {

namespace {

// A rank's labelled episodes as bytes: per episode its name, its float and int16 columns
// and its credit (NaN progress passes through untouched).
void pack(dist::PackedBytes& out, const EpisodeLabelling& e) {
  out.text(e.credit.name);
  out.count(e.labels.floats.size());
  for (const auto& [key, column] : e.labels.floats) {
    out.text(key);
    out.values(column);
  }
  out.count(e.labels.ints.size());
  for (const auto& [key, column] : e.labels.ints) {
    out.text(key);
    out.values(column);
  }
  out.values(e.credit.credit);
}

EpisodeLabelling unpack(dist::UnpackedBytes& in, const std::map<std::string, const EpisodeInfo*>& infos) {
  EpisodeLabelling e;
  e.credit.name = in.text();
  for (uint64_t i = 0, n = in.count(); i < n; ++i) {
    const std::string key = in.text();
    e.labels.floats[key] = in.values<float>();
  }
  for (uint64_t i = 0, n = in.count(); i < n; ++i) {
    const std::string key = in.text();
    e.labels.ints[key] = in.values<int16_t>();
  }
  e.credit.credit = in.values<double>();
  // The episode's attributes as the store lists them (what EpisodeReader::read returns too).
  const auto it = infos.find(e.credit.name);
  if (it == infos.end()) throw Error("a rank labelled an episode the store does not list", {"", e.credit.name, ""});
  e.credit.info = *it->second;
  return e;
}

}  // namespace

CreditLabelling label_episodes_sharded(dist::ProcessGroup* group, const Critic& critic, const std::string& critic_path,
                                       const std::string& data_path, const CreditConfig& config) {
  if (!group) return label_episodes(critic, critic_path, data_path, config);
  validate_credit_config(config);
  EpisodeReader reader(data_path);
  critic.check_compatible(reader);
  const std::vector<EpisodeInfo>& all = reader.episodes();
  const auto [begin, end] = dist::shard_range(static_cast<int64_t>(all.size()), group->rank(), group->world_size());
  dist::PackedBytes mine;
  for (int64_t i = begin; i < end; ++i) {
    const Episode e = reader.read(all[static_cast<size_t>(i)].name, critic.read_options());
    pack(mine, label_episode(critic, e, data_path, config));
  }
  // Blocks of episodes of different lengths take the ranks unequal times.
  group->wait_for_all("labelling " + data_path);
  std::map<std::string, const EpisodeInfo*> infos;
  for (const EpisodeInfo& info : all) infos[info.name] = &info;
  std::vector<EpisodeLabelling> episodes;
  episodes.reserve(all.size());
  for (const std::string& block : group->all_gather_bytes(mine.bytes(), "gathering the labels of " + data_path)) {
    dist::UnpackedBytes in(block, "a rank's labels of " + data_path);
    while (!in.done()) episodes.push_back(unpack(in, infos));
  }
  if (episodes.size() != all.size()) {
    throw Error(
        "the ranks labelled " + std::to_string(episodes.size()) + " of " + std::to_string(all.size()) + " episodes",
        {data_path, "", ""});
  }
  return assemble_labelling(std::move(episodes), critic, critic_path, data_path, config);
}

}  // namespace pace

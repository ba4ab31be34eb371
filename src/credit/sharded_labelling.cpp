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

// What a rank sends of each labelled episode (dist/packed_bytes.h), both directions: its
// name, its float and int16 columns and its credit (NaN progress passes through untouched).
const auto labelling_fields = [](auto& v, auto& e) {
  v(e.credit.name);
  v(e.labels.floats);
  v(e.labels.ints);
  v(e.credit.credit);
};

EpisodeLabelling unpack(dist::UnpackedBytes& in, const std::map<std::string, const EpisodeInfo*>& infos) {
  EpisodeLabelling e = dist::unpack_record<EpisodeLabelling>(in, labelling_fields);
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
    dist::pack_record(mine, label_episode(critic, e, data_path, config), labelling_fields);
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

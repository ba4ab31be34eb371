// Critic results split over ranks: see sharded_critic_results.h.
#include "critic/sharded_critic_results.h"

#include <map>
#include <memory>

#include "core/error.h"
#include "data/episode_store.h"
#include "dist/environment.h"
#include "dist/packed_bytes.h"
#include "dist/process_group.h"

namespace pace {

namespace {

// The results of episodes [begin, end) of the list, each store opened once.
std::vector<CriticEpisodeResult> results_of(const Critic& critic, const std::vector<StoredEpisode>& episodes,
                                            int64_t begin, int64_t end) {
  std::map<std::string, std::unique_ptr<EpisodeReader>> readers;
  std::vector<CriticEpisodeResult> out;
  for (int64_t i = begin; i < end; ++i) {
    const StoredEpisode& s = episodes[static_cast<size_t>(i)];
    auto& reader = readers[s.file];
    if (!reader) reader = std::make_unique<EpisodeReader>(s.file);
    const Episode e = reader->read(s.demo, critic.read_options());
    out.push_back(std::move(critic_episode_results(critic, {&e}, s.file).at(0)));
  }
  return out;
}

// What a rank sends of each episode's result (dist/packed_bytes.h), both directions.
const auto result_fields = [](auto& v, auto& r) {
  v(r.task_id);
  v(r.outcome);
  v(r.target);
  v(r.cost_hat);
  v(r.cost_raw);
  v(r.phase);
  v(r.phase_pred);
  v(r.progress_pred);
  v(r.progress_target);
};

}  // namespace

std::vector<CriticEpisodeResult> critic_stored_results(dist::ProcessGroup* group, const Critic& critic,
                                                       const std::vector<StoredEpisode>& episodes) {
  const int64_t n = static_cast<int64_t>(episodes.size());
  if (!group) return results_of(critic, episodes, 0, n);
  const auto [begin, end] = dist::shard_range(n, group->rank(), group->world_size());
  dist::PackedBytes mine;
  for (const CriticEpisodeResult& r : results_of(critic, episodes, begin, end)) dist::pack_record(mine, r, result_fields);
  // Blocks of episodes of different lengths take the ranks unequal times.
  group->wait_for_all("the critic's evaluation");
  std::vector<CriticEpisodeResult> all;
  all.reserve(episodes.size());
  for (const std::string& block : group->all_gather_bytes(mine.bytes(), "gathering the critic's evaluation")) {
    dist::UnpackedBytes in(block, "a rank's critic results");
    while (!in.done()) all.push_back(dist::unpack_record<CriticEpisodeResult>(in, result_fields));
  }
  if (static_cast<int64_t>(all.size()) != n) {
    throw Error("the ranks evaluated " + std::to_string(all.size()) + " of " + std::to_string(n) + " episodes");
  }
  return all;
}

}  // namespace pace

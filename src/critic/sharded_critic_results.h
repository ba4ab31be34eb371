#pragma once
// critic_episode_results over a list of stored episodes, split across the ranks of a
// data-parallel group: each rank runs the critic on a contiguous block of the list
// (dist::shard_range), and the blocks are gathered in rank order, so every rank holds the
// results of one process, in the list's order, exactly (an episode's result depends on that
// episode alone). Torch-free header.
#include <string>
#include <vector>

#include "critic/critic.h"

namespace pace::dist {
class ProcessGroup;
}

namespace pace {

struct StoredEpisode {
  std::string file;  // episode store (.h5)
  std::string demo;  // demo name inside it
};

// Every rank calls it with the same arguments. A null group runs the whole list here. The
// caller has checked the stores against the critic (Critic::check_compatible).
std::vector<CriticEpisodeResult> critic_stored_results(dist::ProcessGroup* group, const Critic& critic,
                                                       const std::vector<StoredEpisode>& episodes);

}  // namespace pace

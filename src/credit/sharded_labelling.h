#pragma once
// label_episodes across the ranks of a data-parallel group: each rank runs the critic on a
// contiguous block of the store's episodes (dist::shard_range over the store's order), the
// blocks are gathered in rank order, and the conditions (task-wise quantiles over every
// episode's credit) are assigned from all of them. Each episode's columns depend on that
// episode alone and the credits are exchanged as the doubles they are, so the result is the
// one-process labelling exactly. Torch-free header.
#include <string>

#include "credit/credit_labelling.h"

namespace pace::dist {
class ProcessGroup;
}

namespace pace {

// Every rank calls it with the same arguments and returns the whole labelling (the caller's
// rank 0 writes it). A null group is label_episodes.
CreditLabelling label_episodes_sharded(dist::ProcessGroup* group, const Critic& critic, const std::string& critic_path,
                                       const std::string& data_path, const CreditConfig& config);

}  // namespace pace

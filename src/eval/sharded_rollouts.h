#pragma once
// sim::collect_to_store across the ranks of a data-parallel group. The tasks are split over
// the ranks in contiguous blocks: a task's episodes stay on one rank, because a policy samples
// the chunks of a task's environments together (sim/collect.h), so splitting a task would
// change its episodes. Each rank writes its block to a shard store beside `path`
// ("<path>.rank<r>-of-<N>.h5", through the store's own atomic commit); after a barrier rank 0
// copies the shards in rank order into `path` (atomically) and removes them. The merged store
// holds the episodes of one process with the same options, in the same order and under the
// same demo names. The shards' folder must be one that every rank sees (on a cluster, a
// shared filesystem). Torch-free header.
#include <cstdint>
#include <string>

#include "eval/rollout_evaluation.h"
#include "sim/collect.h"

namespace pace::dist {
class ProcessGroup;
}

namespace pace::eval {

// Every rank returns the summary of the whole collection. A null group is collect_to_store, and
// only then can a filmer be given: with a group a filmer is a pace::Error naming --video (one
// process films), before anything runs.
sim::CollectSummary collect_to_store_sharded(dist::ProcessGroup* group, const std::string& path,
                                             const sim::CollectOptions& options,
                                             const sim::ActionSourceFactory& make_source, int64_t round,
                                             ProgressBar* progress = nullptr, sim::RolloutFilmer* filmer = nullptr);

// evaluate_rollouts across the ranks, its tasks split as above: every rank returns the result
// of one process with the same options; with `record_path`, the recorded rollouts are merged
// into it like a collection. A filmer as for collect_to_store_sharded: one process films.
EvalResult evaluate_rollouts_sharded(dist::ProcessGroup* group, const RolloutEvalOptions& options,
                                     const sim::ActionSourceFactory& factory, ProgressBar* progress = nullptr,
                                     const std::string& record_path = "", sim::RolloutFilmer* filmer = nullptr);

// The shard store rank `rank` of `world_size` writes for `path`.
std::string collect_shard_path(const std::string& path, int rank, int world_size);

}  // namespace pace::eval

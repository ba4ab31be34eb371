#pragma once
// objective_loss's gradient over one global batch, computed in in-process shards (issue 14,
// nn/data_parallel_shards.h): shard s evaluates rows shard_bounds(B, s, N) of the batch on
// replica s and its own thread, and the replicas' gradients are added into the master's in
// shard order. Every shard draws the conditions and noise of the whole batch (draw_terms
// with a BatchShard), shard 0 from `generator` and the others from copies of its state, so the
// draws, and `generator`'s state afterwards, are those of one unsharded step, and the master's
// gradient is the one-thread gradient up to float summation order.
// Learning code only (includes LibTorch).
#include <torch/torch.h>

#include "nn/data_parallel_shards.h"
#include "policy/flow_policy.h"
#include "policy/objectives.h"
#include "policy/policy_chunks.h"

namespace pace {

// Accumulates into the master's (replicas.module(0)) gradients and returns the batch's loss
// (`loss` a detached scalar) with the term means and counts of all shards. The last
// `unconditional_only` rows of `frames` are the unconditional term's own (PolicyBatch).
ObjectiveLoss sharded_objective_gradient(nn::ShardThreads& threads, nn::ShardReplicas<FlowPolicy>& replicas,
                                         const PolicyChunks& chunks, const torch::Tensor& frames,
                                         int64_t unconditional_only, PolicyObjective objective, const PolicyConfig& config,
                                         at::Generator& generator);

}  // namespace pace

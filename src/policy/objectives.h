#pragma once
// The four distillation objectives over one batch of action chunks, paper eq (12)-(16):
//   sft    eq (12): L_FM(o, a, none) on all data;
//   prcfg  eq (14): E_D[L_FM(o, a, none)] + beta_pos E_k E_{i in P^(k)}[L_FM(o, a, pos)];
//   facd   eq (16): E_D[L_FM(o, a, none) + w 1{g~ != none} L_FM(o, a, g~)], g~ = g dropped to
//                   none with probability p_drop;
//   recap  the ReCAP baseline (pi*0.6's RECAP as RLinf and lerobot do it): a binary indicator
//          (labels' positive, or a demonstration -> positive; anything else -> negative),
//          dropped to none with probability p_drop, one term E_D[L_FM(o, a, g~)].
// Every term of a batch (unconditional and conditional) is evaluated in ONE velocity pass.
// Learning code only.
#include <torch/torch.h>

#include "policy/flow_policy.h"

namespace pace {

struct PolicyBatch {
  nn::ObsBatch obs;
  torch::Tensor actions;    // [N, H, A] standardised action chunks
  torch::Tensor mask;       // [N, H] float: 1 for real steps, 0 for the padding past an episode's end
  torch::Tensor condition;  // [N] int64: the labels' condition (Condition ids), 0 without labels
  torch::Tensor task;       // [N] int64: dense task index, for the task-wise mean of eq (14)
  torch::Tensor demo;       // [N] bool: the chunk comes from an expert demonstration
  torch::Tensor success;    // [N] bool: the chunk's episode succeeded (every demonstration does)
  // The last this many rows of the (global) batch train PR-CFG's and FACD's unconditional term
  // alone, the rows before them the conditional terms (PolicyConfig::unconditional_batch);
  // 0: every term reads the one batch.
  int64_t unconditional_only = 0;
};

// One rank's part of a data-parallel batch: the labels of the whole global batch (the
// objectives' weights and random draws depend on all of it), and the rows
// [row_begin, row_end) of it that this rank's PolicyBatch holds.
struct BatchShard {
  torch::Tensor condition, task, demo, success;  // [N_global], as in PolicyBatch
  int64_t row_begin = 0, row_end = 0;
  int64_t unconditional_only = 0;  // as in PolicyBatch, of the global batch
};

struct ObjectiveLoss {
  torch::Tensor loss;                // scalar, differentiable
  double unconditional = 0.0;        // mean L_FM of the g = none terms (NaN if none)
  double conditional = 0.0;          // mean L_FM of the g != none terms (NaN if none)
  int64_t conditional_terms = 0;
  // Sums and counts behind the two means, so that ranks can combine theirs.
  double unconditional_sum = 0.0, conditional_sum = 0.0;
  int64_t unconditional_terms = 0;
};

// eq (11)-(12) per term: a^tau = (1 - tau) eps + tau a, loss ||v - (a - eps)||^2 averaged over
// the real steps of the chunk (mask) and the action dimensions, with the noise given:
// eps [M, H, A] ~ N(0, I), tau [M] ~ U(0, 1). Returns [M]. LibTorch's autograd path, the reference.
torch::Tensor flow_matching_terms(FlowPolicy& policy, const torch::Tensor& features, const torch::Tensor& actions,
                                  const torch::Tensor& mask, const torch::Tensor& condition, const torch::Tensor& eps,
                                  const torch::Tensor& tau);

// ReCAP's binary indicator from a labels' condition column: positive stays positive, and so
// does every demonstration frame; anything else (none or negative) is negative.
torch::Tensor recap_indicator(const torch::Tensor& condition, const torch::Tensor& demo);

// The labels every term's weight and draw reads, of the global batch: [N] each, as in PolicyBatch.
struct BatchLabels {
  torch::Tensor condition, task, demo, success;
};

// The terms of one batch under an objective: the batch row each reads, the condition fed to
// v_theta and its weight in the loss ([M] int64, int64, float), with the condition dropout's
// draws from `generator`. Rows [0, n_main) are the shared batch, the rest the unconditional
// term's own. native: plain loops (the fused path); else LibTorch's operators (the
// reference); the two give the same tensors bit for bit from the same draws.
struct ObjectiveTerms {
  torch::Tensor rows, cond, weight;
};
ObjectiveTerms objective_terms(PolicyObjective objective, const BatchLabels& labels, int64_t n_main,
                               const PolicyConfig& config, at::Generator& generator, bool native);

// With `shard`, `batch` holds only the shard's rows: every rank draws the terms, weights and
// noise of the whole global batch from the same generator (so the draws do not depend on the
// number of ranks) and evaluates the terms of its rows; the returned loss is its share, and
// the shares of all ranks sum to the one-process loss. Empty shards are allowed.
ObjectiveLoss objective_loss(FlowPolicy& policy, PolicyObjective objective, const PolicyBatch& batch,
                             const PolicyConfig& config, at::Generator& generator, const BatchShard* shard = nullptr);

// The terms this process evaluates, with their draws: objective_terms over the global batch's
// labels, then each term's noise eps [m, H, A] and time tau [m] (in that order from
// `generator`), and, with `shard`, the terms whose rows the shard holds, `rows` in its own
// numbering. objective_loss's first half; native as in objective_terms.
struct DrawnTerms {
  torch::Tensor rows, cond, eps, tau, weight;  // [m] int64, [m] int64, [m, H, A], [m], [m] float
};
DrawnTerms draw_terms(PolicyObjective objective, const PolicyBatch& batch, const PolicyConfig& config,
                      at::Generator& generator, const BatchShard* shard, bool native);

// objective_loss's gradient, written into every trainable parameter's gradient (not added to
// it: the step goes through nn::TrainStep::with_gradient), and the loss (`loss` detached) with
// its term statistics. On the fused path with a layout it supports, without an autograd graph
// (policy/graph_free_objective.h); else objective_loss and its backward after a zero fill.
ObjectiveLoss objective_gradient(FlowPolicy& policy, PolicyObjective objective, const PolicyBatch& batch,
                                 const PolicyConfig& config, at::Generator& generator,
                                 const BatchShard* shard = nullptr);

}  // namespace pace

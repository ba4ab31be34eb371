#pragma once
// The policy's training gradient without an autograd graph, in the manner of rl-tools' fixed
// networks: for the fused path's architecture (PolicyConfig::fused_kernels; vector keys, the
// `features` projection and the instruction; no image key) every pass of objective_loss and its
// backward is a BLAS GEMM or one loop: the encoder's (nn::ObservationEncoderImpl::
// forward_graph_free), the terms' rows of f(o), emb(tau), emb(g) and eq (11)'s a^tau written
// into the head's input, the head (nn/mlp_kernel.h), the loss of eq (12)
// (policy/flow_matching_kernel.h), and back, each parameter's gradient written in place.
// Why: a shard of a two-thread step ran every operator of the whole step's graph on half the
// rows (the encoder's cat, projection and LayerNorm with their backward nodes, twenty
// AccumulateGrad nodes, the lookups and views around the head): a fixed cost both shards paid
// at once (docs/performance.md, "The two-thread step, measured").
//
// Numerics: the fused path's autograd graph within float tolerance, not bit for bit (the
// projection's bias added after its product, LayerNorm's statistics in double); against the
// reference (LibTorch's autograd, fused_kernels = false) within the tolerances of
// tests/policy/test_fused_policy.cpp. The same inputs give the same bits every time.
// Learning code only (includes LibTorch).
#include <torch/torch.h>

#include "policy/objectives.h"

namespace pace {

// Whether `policy`'s architecture has the graph-free gradient: the fused path, plain MLPs and
// an encoder that supports_graph_free().
bool graph_free_supported(FlowPolicy& policy);

struct GraphFreeLoss {
  float loss = 0.0f;    // sum_m weight_m L_FM(m), summed in double and rounded as the fused operator's
  torch::Tensor terms;  // L_FM [m]
};
// The gradient of the loss of `terms` over `batch` written into every trainable parameter's
// gradient (a term-free shard writes zeros).
GraphFreeLoss graph_free_objective_gradient(FlowPolicy& policy, const PolicyBatch& batch, const DrawnTerms& terms);

}  // namespace pace

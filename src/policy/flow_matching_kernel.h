#pragma once
// The flow-matching loss of paper eq (11)-(12) and its gradient as plain loops over raw arrays:
// the fused path's loss operator (policy/objectives.cpp) and the graph-free training step
// (policy/graph_free_objective.h) both run these. Torch-free.
//
// For M terms of chunks [H, A]: a^tau = (1 - tau) eps + tau a (eq 11);
// L_FM(m) = sum_h mask_mh mean_a (v - (a - eps))^2 / max(sum_h mask_mh, 1) (eq 12), and the loss
// sum_m weight_m L_FM(m) summed in double.
#include <cstdint>

namespace pace {

// a_tau[m] (row stride ld_out) = (1 - tau_m) eps[m] + tau_m a[m], the reference's float
// operations in its order (the same bits as LibTorch's for a build without FMA contraction).
// actions, eps [M, per_term] contiguous.
void interpolate_noise_and_data(const float* actions, const float* eps, const float* tau, int64_t M, int64_t per_term,
                                float* a_tau, int64_t ld_out);

// Returns the loss; diff [M, H, A] gets v - (a - eps), scale [M] weight_m / max(sum mask, 1),
// terms [M] L_FM(m): what the backward reads. mask [M, H] float, weight [M].
double flow_matching_loss_forward(const float* v, const float* actions, const float* eps, const float* mask,
                                  const float* weight, int64_t M, int64_t H, int64_t A, float* diff, float* scale,
                                  float* terms);

// grad_v [M, H, A] = g d loss / d v = g scale_m mask_mh (2 / A) diff (written).
void flow_matching_loss_backward(float g, const float* diff, const float* scale, const float* mask, int64_t M,
                                 int64_t H, int64_t A, float* grad_v);

}  // namespace pace

#include "policy/objectives.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"
#include "nn/gather_rows.h"

namespace pace {

torch::Tensor flow_matching_terms(FlowPolicy& policy, const torch::Tensor& features, const torch::Tensor& actions,
                                  const torch::Tensor& mask, const torch::Tensor& condition, const torch::Tensor& eps,
                                  const torch::Tensor& tau) {
  const int64_t m = actions.size(0);
  torch::Tensor t = tau.reshape({m, 1, 1});
  torch::Tensor a_tau = (1.0 - t) * eps + t * actions;                         // eq (11)
  torch::Tensor v = policy->velocity(features, a_tau, tau, condition);
  torch::Tensor sq = (v - (actions - eps)).pow(2).mean(2);                     // eq (12), [M, H]
  return (sq * mask).sum(1) / mask.sum(1).clamp_min(1.0);
}

namespace {
// eq (12) and the loss of a batch, sum_m weight_m L_FM(m), as ONE autograd operator (the
// fused path, PolicyConfig::fused_kernels): the same arithmetic as flow_matching_terms'
// element-wise chain and the weighted sum after it (about a dozen operators and as many graph
// nodes), in one pass forward and one backward. Inputs v [M, H, A] (requires grad), actions and
// eps [M, H, A], mask [M, H], weight [M]; outputs the loss (scalar, differentiable) and the
// terms L_FM [M] (not differentiable). Equal to the reference within float tolerance: the sums
// are in another order (the loss in double).
class FlowMatchingLossFunction : public torch::autograd::Function<FlowMatchingLossFunction> {
 public:
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& v_in,
                                                const torch::Tensor& actions_in, const torch::Tensor& eps_in,
                                                const torch::Tensor& mask_in, const torch::Tensor& weight_in) {
    const torch::Tensor v = v_in.contiguous(), actions = actions_in.contiguous(), eps = eps_in.contiguous();
    const torch::Tensor mask = mask_in.to(torch::kFloat32).contiguous(), weight = weight_in.to(torch::kFloat32).contiguous();
    const int64_t M = v.size(0), H = v.size(1), A = v.size(2);
    torch::Tensor diff = torch::empty_like(v);    // v - (a - eps), kept for the backward
    torch::Tensor scale = torch::empty({M}, v.options());  // weight_m / max(sum_h mask, 1)
    torch::Tensor terms = torch::empty({M}, v.options());
    const float *pv = v.data_ptr<float>(), *pa = actions.data_ptr<float>(), *pe = eps.data_ptr<float>();
    const float *pm = mask.data_ptr<float>(), *pw = weight.data_ptr<float>();
    float *pd = diff.data_ptr<float>(), *ps = scale.data_ptr<float>(), *pt = terms.data_ptr<float>();
    double loss = 0.0;
    for (int64_t m = 0; m < M; ++m) {
      float masked = 0.0f, real_steps = 0.0f;
      for (int64_t h = 0; h < H; ++h) {
        const int64_t row = (m * H + h) * A;
        float sq = 0.0f;
        for (int64_t a = 0; a < A; ++a) {
          const float d = pv[row + a] - (pa[row + a] - pe[row + a]);  // v - (a - eps), eq (12)
          pd[row + a] = d;
          sq += d * d;
        }
        masked += pm[m * H + h] * (sq / static_cast<float>(A));  // mean over A, then the mask
        real_steps += pm[m * H + h];
      }
      const float denom = std::max(real_steps, 1.0f);
      pt[m] = masked / denom;
      ps[m] = pw[m] / denom;
      loss += static_cast<double>(pw[m]) * pt[m];
    }
    ctx->save_for_backward({diff, scale, mask});
    ctx->mark_non_differentiable({terms});
    return {torch::tensor(static_cast<float>(loss)), terms};
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grad_outputs) {
    if (torch::GradMode::is_enabled()) throw Error("the fused flow-matching loss has no second derivative");
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &diff = saved[0], &scale = saved[1], &mask = saved[2];
    const int64_t M = diff.size(0), H = diff.size(1), A = diff.size(2);
    const float g = grad_outputs[0].item<float>();
    torch::Tensor grad_v = torch::empty_like(diff);
    const float *pd = diff.data_ptr<float>(), *ps = scale.data_ptr<float>(), *pm = mask.data_ptr<float>();
    float* pg = grad_v.data_ptr<float>();
    const float two_over_a = 2.0f / static_cast<float>(A);
    for (int64_t m = 0; m < M; ++m) {
      for (int64_t h = 0; h < H; ++h) {
        // d loss / d v = g weight_m mask_mh / max(sum mask, 1) (2 / A) (v - (a - eps)).
        const float f = g * ps[m] * pm[m * H + h] * two_over_a;
        const int64_t row = (m * H + h) * A;
        for (int64_t a = 0; a < A; ++a) pg[row + a] = f * pd[row + a];
      }
    }
    return {grad_v, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// The loss of a batch of terms, sum_m weight_m L_FM(m), and the terms (detached).
struct WeightedTerms {
  torch::Tensor loss, terms;
};

WeightedTerms weighted_flow_matching(FlowPolicy& policy, const torch::Tensor& features, const torch::Tensor& actions,
                                     const torch::Tensor& mask, const torch::Tensor& condition,
                                     const torch::Tensor& eps, const torch::Tensor& tau, const torch::Tensor& weight) {
  if (!policy->config().fused_kernels) {
    torch::Tensor terms = flow_matching_terms(policy, features, actions, mask, condition, eps, tau);
    return {(terms * weight).sum(), terms.detach()};
  }
  const int64_t m = actions.size(0);
  torch::Tensor a_tau;
  {
    torch::NoGradGuard no_grad;  // data and noise: no gradient flows into eq (11)'s interpolation
    torch::Tensor t = tau.reshape({m, 1, 1});
    a_tau = (1.0 - t) * eps + t * actions;  // eq (11)
  }
  torch::Tensor v = policy->velocity(features, a_tau, tau, condition);
  torch::autograd::variable_list out = FlowMatchingLossFunction::apply(v, actions, eps, mask, weight);
  return {out[0], out[1]};
}

WeightedTerms weighted_flow_matching(FlowPolicy& policy, const torch::Tensor& features, const torch::Tensor& actions,
                                     const torch::Tensor& mask, const torch::Tensor& condition,
                                     const torch::Tensor& weight, at::Generator& generator) {
  const int64_t m = actions.size(0);
  auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  // Each term's noise and time, drawn in this order (the one place the unsharded batch draws them).
  torch::Tensor eps = torch::randn(actions.sizes(), generator, f32);
  torch::Tensor tau = torch::rand({m}, generator, f32);
  return weighted_flow_matching(policy, features, actions, mask, condition, eps, tau, weight);
}
}  // namespace

torch::Tensor recap_indicator(const torch::Tensor& condition, const torch::Tensor& demo) {
  torch::Tensor positive = (condition == kBranchPositive).logical_or(demo);
  return torch::where(positive, torch::full_like(condition, kBranchPositive), torch::full_like(condition, kBranchNegative));
}

namespace {
// The terms' rows of the encoder's features: nn::gather_rows on the fused path (its backward
// one native pass, index_select's an add operator per row in this LibTorch), else index_select.
torch::Tensor feature_rows(FlowPolicy& policy, const torch::Tensor& features, const torch::Tensor& rows) {
  return policy->config().fused_kernels ? nn::gather_rows(features, rows) : features.index_select(0, rows);
}

double mean_or_nan(const torch::Tensor& values) {
  if (values.numel() == 0) return std::numeric_limits<double>::quiet_NaN();
  return values.mean().item<double>();
}

// Drops each condition to none with probability p (classifier-free guidance's dropout).
torch::Tensor drop_conditions(const torch::Tensor& condition, double p, at::Generator& generator) {
  torch::Tensor keep = torch::rand({condition.size(0)}, generator, torch::TensorOptions().dtype(torch::kFloat32)) >= p;
  return torch::where(keep, condition, torch::zeros_like(condition));
}
}  // namespace

ObjectiveLoss objective_loss(FlowPolicy& policy, PolicyObjective objective, const PolicyBatch& batch_rows,
                             const PolicyConfig& config, at::Generator& generator, const BatchShard* shard) {
  // The weights and draws below read only the labels of the global batch.
  struct {
    torch::Tensor condition, task, demo, success;
  } batch{shard ? shard->condition : batch_rows.condition, shard ? shard->task : batch_rows.task,
          shard ? shard->demo : batch_rows.demo, shard ? shard->success : batch_rows.success};
  const int64_t n = batch.condition.size(0);
  if (n == 0) throw Error("empty policy batch");
  // Rows [0, n_main) are the batch every term reads; rows [n_main, n), if any, the
  // unconditional term's own (PolicyConfig::unconditional_batch).
  const int64_t own = shard ? shard->unconditional_only : batch_rows.unconditional_only;
  const bool has_unconditional_term = objective == PolicyObjective::kPrcfg || objective == PolicyObjective::kFacd;
  if (own < 0 || own >= n || (own > 0 && !has_unconditional_term)) {
    throw Error("a batch of " + std::to_string(n) + " rows cannot give " + std::to_string(own) +
                    " to the unconditional term of " + objective_name(objective),
                {"", "", "unconditional_batch"});
  }
  const int64_t n_main = n - own;
  torch::Tensor all = torch::arange(n_main, torch::kInt64);
  torch::Tensor none = torch::zeros({n_main}, torch::kInt64);
  torch::Tensor main_condition = batch.condition.slice(0, 0, n_main);
  const double inv_n = 1.0 / static_cast<double>(n_main);
  // The unconditional term of eq (14) and (16): every row (the paper), or the rows of
  // successful episodes, each weighing 1 / (their number) so that the term stays a mean; of
  // the shared batch, or of its own.
  torch::Tensor unc_rows = own > 0 ? torch::arange(n_main, n, torch::kInt64) : all;
  double unc_weight = 1.0 / static_cast<double>(unc_rows.numel());
  if (config.unconditional_set == UnconditionalSet::kSuccesses) {
    if (!batch.success.defined()) throw Error("the batch has no episode outcomes", {"", "", "unconditional_set"});
    unc_rows = unc_rows.masked_select(batch.success.index_select(0, unc_rows));
    unc_weight = unc_rows.numel() > 0 ? 1.0 / static_cast<double>(unc_rows.numel()) : 0.0;
  }

  // Each term is (row of the batch, condition fed to v_theta, weight in the loss).
  torch::Tensor rows, cond, weight;
  switch (objective) {
    case PolicyObjective::kSft: {  // eq (12), g = none
      rows = all;
      cond = none;
      weight = torch::full({n_main}, inv_n);
      break;
    }
    case PolicyObjective::kPrcfg: {  // eq (14)
      torch::Tensor pos_rows = (main_condition == kBranchPositive).nonzero().reshape({-1});
      torch::Tensor pos_weight = torch::empty({0});
      if (pos_rows.numel() > 0) {
        // E_k E_{i in P^(k)}: each task with positives in the batch weighs 1 / K, shared by its positives.
        torch::Tensor pos_task = batch.task.index_select(0, pos_rows);
        torch::Tensor counts = torch::bincount(pos_task).to(torch::kFloat32);
        const double tasks_present = (counts > 0).sum().item<double>();
        pos_weight = config.beta_pos / (tasks_present * counts.index_select(0, pos_task));
      }
      const int64_t u = unc_rows.numel();
      rows = torch::cat({unc_rows, pos_rows});
      cond = torch::cat({torch::zeros({u}, torch::kInt64), torch::full({pos_rows.numel()}, kBranchPositive, torch::kInt64)});
      weight = torch::cat({torch::full({u}, unc_weight), pos_weight});
      break;
    }
    case PolicyObjective::kFacd: {  // eq (16), w = facd_w
      torch::Tensor dropped = drop_conditions(main_condition, config.drop_prob, generator);
      torch::Tensor cond_rows = (dropped != kBranchNone).nonzero().reshape({-1});
      const int64_t u = unc_rows.numel();
      rows = torch::cat({unc_rows, cond_rows});
      cond = torch::cat({torch::zeros({u}, torch::kInt64), dropped.index_select(0, cond_rows)});
      weight = torch::cat({torch::full({u}, unc_weight), torch::full({cond_rows.numel()}, config.facd_w * inv_n)});
      break;
    }
    case PolicyObjective::kRecap: {  // one term per sample with the dropped indicator
      rows = all;
      cond = drop_conditions(recap_indicator(main_condition, batch.demo), config.drop_prob, generator);
      weight = torch::full({n_main}, inv_n);
      break;
    }
  }

  ObjectiveLoss out;
  torch::Tensor terms;
  if (!shard) {
    torch::Tensor features = policy->encode(batch_rows.obs);
    WeightedTerms w = weighted_flow_matching(policy, feature_rows(policy, features, rows),
                                             batch_rows.actions.index_select(0, rows),
                                             batch_rows.mask.index_select(0, rows), cond, weight, generator);
    out.loss = w.loss;
    terms = w.terms;
  } else {
    // The noise of every term of the global batch, in the order one process draws it.
    const int64_t m = rows.size(0);
    auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
    torch::Tensor eps = torch::randn({m, config.chunk_len, config.action_dim}, generator, f32);
    torch::Tensor tau = torch::rand({m}, generator, f32);
    torch::Tensor mine = ((rows >= shard->row_begin).logical_and(rows < shard->row_end)).nonzero().reshape({-1});
    cond = cond.index_select(0, mine);
    if (mine.numel() == 0) {
      // Nothing of the batch here: a loss without parameters, so the step adds no gradient.
      out.loss = torch::zeros({}, torch::TensorOptions().dtype(torch::kFloat32).requires_grad(true));
      terms = torch::zeros({0});
    } else {
      torch::Tensor local = rows.index_select(0, mine) - shard->row_begin;
      torch::Tensor features = policy->encode(batch_rows.obs);
      WeightedTerms w = weighted_flow_matching(
          policy, feature_rows(policy, features, local), batch_rows.actions.index_select(0, local),
          batch_rows.mask.index_select(0, local), cond, eps.index_select(0, mine), tau.index_select(0, mine),
          weight.index_select(0, mine));
      out.loss = w.loss;
      terms = w.terms;
    }
  }
  const torch::Tensor& detached = terms;
  torch::Tensor is_unc = cond == kBranchNone;
  torch::Tensor unc = detached.masked_select(is_unc), con = detached.masked_select(is_unc.logical_not());
  out.unconditional = mean_or_nan(unc);
  out.conditional = mean_or_nan(con);
  out.conditional_terms = con.numel();
  out.unconditional_terms = unc.numel();
  out.unconditional_sum = unc.sum().item<double>();
  out.conditional_sum = con.sum().item<double>();
  return out;
}

}  // namespace pace

#include "policy/objectives.h"

#include <cmath>
#include <limits>

#include "core/error.h"

namespace pace {

torch::Tensor flow_matching_terms(FlowPolicy& policy, const torch::Tensor& features, const torch::Tensor& actions,
                                  const torch::Tensor& mask, const torch::Tensor& condition, at::Generator& generator) {
  const int64_t m = actions.size(0);
  auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  torch::Tensor eps = torch::randn(actions.sizes(), generator, f32);
  torch::Tensor tau = torch::rand({m}, generator, f32);                        // tau ~ U(0, 1)
  return flow_matching_terms(policy, features, actions, mask, condition, eps, tau);
}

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

torch::Tensor recap_indicator(const torch::Tensor& condition, const torch::Tensor& demo) {
  torch::Tensor positive = (condition == kBranchPositive).logical_or(demo);
  return torch::where(positive, torch::full_like(condition, kBranchPositive), torch::full_like(condition, kBranchNegative));
}

namespace {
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
  torch::Tensor all = torch::arange(n, torch::kInt64);
  torch::Tensor none = torch::zeros({n}, torch::kInt64);
  const double inv_n = 1.0 / static_cast<double>(n);
  // The unconditional term of eq (14) and (16): every row (the paper), or the rows of
  // successful episodes, each weighing 1 / (their number) so that the term stays a mean.
  torch::Tensor unc_rows = all;
  double unc_weight = inv_n;
  if (config.unconditional_set == UnconditionalSet::kSuccesses) {
    if (!batch.success.defined()) throw Error("the batch has no episode outcomes", {"", "", "unconditional_set"});
    unc_rows = batch.success.nonzero().reshape({-1});
    unc_weight = unc_rows.numel() > 0 ? 1.0 / static_cast<double>(unc_rows.numel()) : 0.0;
  }

  // Each term is (row of the batch, condition fed to v_theta, weight in the loss).
  torch::Tensor rows, cond, weight;
  switch (objective) {
    case PolicyObjective::kSft: {  // eq (12), g = none
      rows = all;
      cond = none;
      weight = torch::full({n}, inv_n);
      break;
    }
    case PolicyObjective::kPrcfg: {  // eq (14)
      torch::Tensor pos_rows = (batch.condition == kBranchPositive).nonzero().reshape({-1});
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
      torch::Tensor dropped = drop_conditions(batch.condition, config.drop_prob, generator);
      torch::Tensor cond_rows = (dropped != kBranchNone).nonzero().reshape({-1});
      const int64_t u = unc_rows.numel();
      rows = torch::cat({unc_rows, cond_rows});
      cond = torch::cat({torch::zeros({u}, torch::kInt64), dropped.index_select(0, cond_rows)});
      weight = torch::cat({torch::full({u}, unc_weight), torch::full({cond_rows.numel()}, config.facd_w * inv_n)});
      break;
    }
    case PolicyObjective::kRecap: {  // one term per sample with the dropped indicator
      rows = all;
      cond = drop_conditions(recap_indicator(batch.condition, batch.demo), config.drop_prob, generator);
      weight = torch::full({n}, inv_n);
      break;
    }
  }

  ObjectiveLoss out;
  torch::Tensor terms;
  if (!shard) {
    torch::Tensor features = policy->encode(batch_rows.obs);
    terms = flow_matching_terms(policy, features.index_select(0, rows), batch_rows.actions.index_select(0, rows),
                                batch_rows.mask.index_select(0, rows), cond, generator);
    out.loss = (terms * weight).sum();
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
      terms = flow_matching_terms(policy, features.index_select(0, local), batch_rows.actions.index_select(0, local),
                                  batch_rows.mask.index_select(0, local), cond, eps.index_select(0, mine),
                                  tau.index_select(0, mine));
      out.loss = (terms * weight.index_select(0, mine)).sum();
    }
  }
  torch::Tensor detached = terms.detach();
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

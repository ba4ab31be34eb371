#include "policy/objectives.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/error.h"
#include "nn/data_parallel_shards.h"
#include "nn/gather_rows.h"
#include "policy/flow_matching_kernel.h"
#include "policy/graph_free_objective.h"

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
    const double loss = flow_matching_loss_forward(
        v.data_ptr<float>(), actions.data_ptr<float>(), eps.data_ptr<float>(), mask.data_ptr<float>(),
        weight.data_ptr<float>(), M, H, A, diff.data_ptr<float>(), scale.data_ptr<float>(), terms.data_ptr<float>());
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
    flow_matching_loss_backward(g, diff.data_ptr<float>(), scale.data_ptr<float>(), mask.data_ptr<float>(), M, H, A,
                                grad_v.data_ptr<float>());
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
  // eq (11)'s interpolation of data and noise (no gradient flows into it) as one loop: the
  // reference's float operations per element, (1 - t) eps + t a, in its order, so the same
  // bits in this project's build for baseline x86-64 (a build for a CPU with FMA may contract
  // the product and the sum and differ in the last bit).
  const torch::Tensor a = actions.contiguous(), e = eps.contiguous(), t_all = tau.to(torch::kFloat32).contiguous();
  torch::Tensor a_tau = torch::empty_like(a);
  const int64_t m = a.size(0), per_term = a.numel() / std::max<int64_t>(m, 1);
  interpolate_noise_and_data(a.data_ptr<float>(), e.data_ptr<float>(), t_all.data_ptr<float>(), m, per_term,
                             a_tau.data_ptr<float>(), per_term);
  torch::Tensor v = policy->velocity(features, a_tau, tau, condition);
  torch::autograd::variable_list out = FlowMatchingLossFunction::apply(v, actions, eps, mask, weight);
  return {out[0], out[1]};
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

namespace {
// The terms through LibTorch's operators (the autograd path, the reference).
ObjectiveTerms reference_terms(PolicyObjective objective, const BatchLabels& batch, int64_t n_main, int64_t n,
                               const PolicyConfig& config, at::Generator& generator) {
  const int64_t own = n - n_main;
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
    unc_rows = unc_rows.masked_select(batch.success.index_select(0, unc_rows));
    unc_weight = unc_rows.numel() > 0 ? 1.0 / static_cast<double>(unc_rows.numel()) : 0.0;
  }
  ObjectiveTerms t;
  switch (objective) {
    case PolicyObjective::kSft: {  // eq (12), g = none
      t.rows = all;
      t.cond = none;
      t.weight = torch::full({n_main}, inv_n);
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
      t.rows = torch::cat({unc_rows, pos_rows});
      t.cond = torch::cat({torch::zeros({u}, torch::kInt64), torch::full({pos_rows.numel()}, kBranchPositive, torch::kInt64)});
      t.weight = torch::cat({torch::full({u}, unc_weight), pos_weight});
      break;
    }
    case PolicyObjective::kFacd: {  // eq (16), w = facd_w
      torch::Tensor dropped = drop_conditions(main_condition, config.drop_prob, generator);
      torch::Tensor cond_rows = (dropped != kBranchNone).nonzero().reshape({-1});
      const int64_t u = unc_rows.numel();
      t.rows = torch::cat({unc_rows, cond_rows});
      t.cond = torch::cat({torch::zeros({u}, torch::kInt64), dropped.index_select(0, cond_rows)});
      t.weight = torch::cat({torch::full({u}, unc_weight), torch::full({cond_rows.numel()}, config.facd_w * inv_n)});
      break;
    }
    case PolicyObjective::kRecap: {  // one term per sample with the dropped indicator
      t.rows = all;
      t.cond = drop_conditions(recap_indicator(main_condition, batch.demo), config.drop_prob, generator);
      t.weight = torch::full({n_main}, inv_n);
      break;
    }
  }
  return t;
}

// The same terms as plain loops over the labels (the fused path): the same rows, conditions
// and float weights bit for bit, from the same draws of `generator` in the same order (each
// weight is the one float operation LibTorch does: a double constant rounded to float, or
// PR-CFG's float(beta_pos) / (float(K) count), as `double / Tensor` fills and divides), without
// the ~30 small operators reference_terms runs per step.
ObjectiveTerms native_terms(PolicyObjective objective, const BatchLabels& batch, int64_t n_main, int64_t n,
                            const PolicyConfig& config, at::Generator& generator) {
  const torch::Tensor condition = batch.condition.to(torch::kInt64).contiguous();
  const int64_t* c = condition.data_ptr<int64_t>();
  const double inv_n = 1.0 / static_cast<double>(n_main);
  std::vector<int64_t> rows, cond;
  std::vector<float> weight;
  // PR-CFG's and FACD's terms start with the unconditional term's rows (see reference_terms),
  // each weighing 1 / their number.
  const auto add_unconditional_terms = [&] {
    const int64_t unc_begin = n > n_main ? n_main : 0, unc_end = n > n_main ? n : n_main;
    const bool successes_only = config.unconditional_set == UnconditionalSet::kSuccesses;
    torch::Tensor success;
    if (successes_only) success = batch.success.to(torch::kBool).contiguous();
    for (int64_t r = unc_begin; r < unc_end; ++r) {
      if (!successes_only || success.data_ptr<bool>()[r]) rows.push_back(r);
    }
    const auto u = rows.size();
    cond.assign(u, kBranchNone);
    weight.assign(u, u > 0 ? static_cast<float>(1.0 / static_cast<double>(u)) : 0.0f);
  };
  const auto keep_draws = [&] {  // drop_conditions' uniform draws, one per row of the shared batch
    return torch::rand({n_main}, generator, torch::TensorOptions().dtype(torch::kFloat32)).contiguous();
  };
  const auto p_drop = static_cast<float>(config.drop_prob);  // `Tensor >= double` compares in float
  switch (objective) {
    case PolicyObjective::kSft:
    case PolicyObjective::kRecap: {
      for (int64_t r = 0; r < n_main; ++r) rows.push_back(r);
      cond.assign(static_cast<size_t>(n_main), kBranchNone);
      if (objective == PolicyObjective::kRecap) {
        const torch::Tensor demo = batch.demo.to(torch::kBool).contiguous();
        const torch::Tensor draws = keep_draws();
        const float* keep = draws.data_ptr<float>();
        for (int64_t r = 0; r < n_main; ++r) {
          const int64_t indicator =
              c[r] == kBranchPositive || demo.data_ptr<bool>()[r] ? kBranchPositive : kBranchNegative;
          cond[static_cast<size_t>(r)] = keep[r] >= p_drop ? indicator : kBranchNone;
        }
      }
      weight.assign(static_cast<size_t>(n_main), static_cast<float>(inv_n));
      break;
    }
    case PolicyObjective::kPrcfg: {
      const torch::Tensor task_t = batch.task.to(torch::kInt64).contiguous();
      const int64_t* task = task_t.data_ptr<int64_t>();
      std::vector<int64_t> counts;
      for (int64_t r = 0; r < n_main; ++r) {
        if (c[r] != kBranchPositive) continue;
        if (task[r] < 0) throw Error("a negative task index in the policy batch");
        if (static_cast<size_t>(task[r]) >= counts.size()) counts.resize(static_cast<size_t>(task[r]) + 1, 0);
        ++counts[static_cast<size_t>(task[r])];
      }
      const auto tasks_present =
          static_cast<float>(std::count_if(counts.begin(), counts.end(), [](int64_t k) { return k > 0; }));
      add_unconditional_terms();
      const auto beta_pos = static_cast<float>(config.beta_pos);
      for (int64_t r = 0; r < n_main; ++r) {
        if (c[r] != kBranchPositive) continue;
        rows.push_back(r);
        cond.push_back(kBranchPositive);
        weight.push_back(beta_pos / (tasks_present * static_cast<float>(counts[static_cast<size_t>(task[r])])));
      }
      break;
    }
    case PolicyObjective::kFacd: {
      const torch::Tensor draws = keep_draws();
      const float* keep = draws.data_ptr<float>();
      add_unconditional_terms();
      const auto w = static_cast<float>(config.facd_w * inv_n);
      for (int64_t r = 0; r < n_main; ++r) {
        if (keep[r] < p_drop || c[r] == kBranchNone) continue;  // dropped to none, or none already
        rows.push_back(r);
        cond.push_back(c[r]);
        weight.push_back(w);
      }
      break;
    }
  }
  return {torch::tensor(rows, torch::kInt64), torch::tensor(cond, torch::kInt64),
          torch::tensor(weight, torch::kFloat32)};
}

}  // namespace

ObjectiveTerms objective_terms(PolicyObjective objective, const BatchLabels& labels, int64_t n_main,
                               const PolicyConfig& config, at::Generator& generator, bool native) {
  const int64_t n = labels.condition.size(0);
  return native ? native_terms(objective, labels, n_main, n, config, generator)
                : reference_terms(objective, labels, n_main, n, config, generator);
}

namespace {
// The mean of each kind of term, for the log: sums in double over the terms of this process.
void add_term_statistics(const torch::Tensor& terms, const torch::Tensor& cond, ObjectiveLoss& out) {
  if (terms.numel() == 0) {
    out.unconditional = out.conditional = std::numeric_limits<double>::quiet_NaN();
    return;
  }
  const torch::Tensor t = terms.to(torch::kFloat32).contiguous(), g = cond.to(torch::kInt64).contiguous();
  const float* pt = t.data_ptr<float>();
  const int64_t* pg = g.data_ptr<int64_t>();
  for (int64_t i = 0; i < t.numel(); ++i) {
    if (pg[i] == kBranchNone) {
      out.unconditional_sum += pt[i];
      ++out.unconditional_terms;
    } else {
      out.conditional_sum += pt[i];
      ++out.conditional_terms;
    }
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto mean = [nan](double sum, int64_t terms) { return terms > 0 ? sum / static_cast<double>(terms) : nan; };
  out.unconditional = mean(out.unconditional_sum, out.unconditional_terms);
  out.conditional = mean(out.conditional_sum, out.conditional_terms);
}
}  // namespace

DrawnTerms draw_terms(PolicyObjective objective, const PolicyBatch& batch_rows, const PolicyConfig& config,
                      at::Generator& generator, const BatchShard* shard, bool native) {
  // The weights and draws below read only the labels of the global batch.
  const BatchLabels batch{shard ? shard->condition : batch_rows.condition, shard ? shard->task : batch_rows.task,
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
  if (config.unconditional_set == UnconditionalSet::kSuccesses && !batch.success.defined())
    throw Error("the batch has no episode outcomes", {"", "", "unconditional_set"});
  const ObjectiveTerms terms = objective_terms(objective, batch, n - own, config, generator, native);
  // The noise of every term of the global batch, in the order one process draws it.
  const int64_t m = terms.rows.size(0);
  auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  DrawnTerms d{terms.rows, terms.cond, torch::randn({m, config.chunk_len, config.action_dim}, generator, f32),
               torch::rand({m}, generator, f32), terms.weight};
  if (!shard) return d;
  // The terms whose rows this shard holds, and those rows in its own numbering.
  std::vector<int64_t> mine_index, local_rows;
  {
    const torch::Tensor r = d.rows.contiguous();
    const int64_t* pr = r.data_ptr<int64_t>();
    for (int64_t i = 0; i < m; ++i) {
      if (pr[i] < shard->row_begin || pr[i] >= shard->row_end) continue;
      mine_index.push_back(i);
      local_rows.push_back(pr[i] - shard->row_begin);
    }
  }
  const torch::Tensor mine = torch::tensor(mine_index, torch::kInt64);
  return {torch::tensor(local_rows, torch::kInt64), d.cond.index_select(0, mine), d.eps.index_select(0, mine),
          d.tau.index_select(0, mine), d.weight.index_select(0, mine)};
}

ObjectiveLoss objective_loss(FlowPolicy& policy, PolicyObjective objective, const PolicyBatch& batch_rows,
                             const PolicyConfig& config, at::Generator& generator, const BatchShard* shard) {
  const bool fused = policy->config().fused_kernels;
  const DrawnTerms d = draw_terms(objective, batch_rows, config, generator, shard, fused);
  ObjectiveLoss out;
  torch::Tensor terms;
  if (d.rows.numel() == 0) {
    // No term here: a loss without parameters, so the step adds no gradient.
    out.loss = torch::zeros({}, torch::TensorOptions().dtype(torch::kFloat32).requires_grad(true));
    terms = torch::zeros({0});
  } else {
    torch::Tensor features = policy->encode(batch_rows.obs);
    WeightedTerms w = weighted_flow_matching(policy, feature_rows(policy, features, d.rows),
                                             batch_rows.actions.index_select(0, d.rows),
                                             batch_rows.mask.index_select(0, d.rows), d.cond, d.eps, d.tau, d.weight);
    out.loss = w.loss;
    terms = w.terms;
  }
  if (fused) {
    add_term_statistics(terms, d.cond, out);
    return out;
  }
  const torch::Tensor& detached = terms;
  torch::Tensor is_unc = d.cond == kBranchNone;
  torch::Tensor unc = detached.masked_select(is_unc), con = detached.masked_select(is_unc.logical_not());
  out.unconditional = mean_or_nan(unc);
  out.conditional = mean_or_nan(con);
  out.conditional_terms = con.numel();
  out.unconditional_terms = unc.numel();
  out.unconditional_sum = unc.sum().item<double>();
  out.conditional_sum = con.sum().item<double>();
  return out;
}

ObjectiveLoss objective_gradient(FlowPolicy& policy, PolicyObjective objective, const PolicyBatch& batch,
                                 const PolicyConfig& config, at::Generator& generator, const BatchShard* shard) {
  if (graph_free_supported(policy)) {
    const DrawnTerms d = draw_terms(objective, batch, config, generator, shard, true);
    const GraphFreeLoss g = graph_free_objective_gradient(policy, batch, d);
    ObjectiveLoss out;
    out.loss = torch::tensor(g.loss);
    add_term_statistics(g.terms, d.cond, out);
    return out;
  }
  nn::zero_gradients(policy->trainable_parameters());
  ObjectiveLoss out = objective_loss(policy, objective, batch, config, generator, shard);
  out.loss.backward();
  out.loss = out.loss.detach();
  return out;
}

}  // namespace pace

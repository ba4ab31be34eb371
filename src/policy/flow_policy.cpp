#include "policy/flow_policy.h"

#include "core/error.h"
#include "nn/fused_mlp.h"
#include "nn/gather_rows.h"
#include "nn/mlp_kernel.h"
#include "nn/packed_gemm.h"

namespace pace {

namespace {
// tau in [0, 1] is scaled before the sinusoidal embedding so that its frequencies (1 down to
// 1 / 10000) resolve the unit interval, as diffusion models embed t * 1000.
constexpr double kTimeScale = 1000.0;
constexpr double kTimeMaxPeriod = 10000.0;
// A dimension whose training actions are constant (e.g. an unused gripper) keeps std 1.
// Floor of the per-dimension action scale, in action units (metres or radians per step).
// A dimension the demonstrations never move (e.g. yaw in a top-down task) has std 0; giving
// it scale 1 turned the sampler's O(1) error in normalised space into ~0.3 rad of drift per
// step. At the floor the same error is ~1e-3 per step, below the expert's own noise.
constexpr double kActionStdFloor = 1e-3;
}  // namespace

nn::ObservationEncoderOptions policy_encoder_options(const PolicyConfig& config, const nn::ObservationLayout& layout) {
  return nn::encoder_options(config.encoder, layout, config.obs_dim);
}

FlowPolicyImpl::FlowPolicyImpl(const PolicyConfig& config, const nn::ObservationLayout& layout) : config_(config) {
  config_.validate();
  encoder_ = register_module("encoder", nn::ObservationEncoder(policy_encoder_options(config_, layout)));
  condition_embedding_ = register_module("condition_embedding", torch::nn::Embedding(3, config_.condition_embed_dim));
  const int64_t chunk = static_cast<int64_t>(config_.chunk_len) * config_.action_dim;
  const int64_t in = config_.obs_dim + config_.time_embed_dim + config_.condition_embed_dim + chunk;
  head_ = register_module("head", nn::Mlp(in, config_.hidden, chunk));
  head_->set_fused(config_.fused_kernels);
  encoder_->set_fused_mlps(config_.fused_kernels);
  action_mean_ = register_buffer("action_mean", torch::zeros({config_.action_dim}));
  action_std_ = register_buffer("action_std", torch::ones({config_.action_dim}));
  set_encoder_frozen(config_.freeze_encoder);
}

torch::Tensor FlowPolicyImpl::encode(const nn::ObsBatch& obs) {
  if (encoder_frozen_) {
    torch::NoGradGuard no_grad;
    return encoder_->forward(obs);
  }
  return encoder_->forward(obs);
}

torch::Tensor FlowPolicyImpl::time_embedding(const torch::Tensor& tau) const {
  return nn::sinusoidal_embedding(tau.reshape({-1}) * kTimeScale, config_.time_embed_dim, kTimeMaxPeriod);
}

torch::Tensor FlowPolicyImpl::velocity(const torch::Tensor& features, const torch::Tensor& a_tau,
                                       const torch::Tensor& tau, const torch::Tensor& condition) {
  const int64_t n = a_tau.size(0);
  torch::Tensor t_emb = time_embedding(tau);
  // On the fused path the lookup is nn::gather_rows (the same rows, a one-pass native backward).
  torch::Tensor ids = condition.reshape({-1}).to(torch::kInt64);
  torch::Tensor g_emb = config_.fused_kernels ? nn::gather_rows(condition_embedding_->weight, ids)
                                              : condition_embedding_->forward(ids);
  std::vector<torch::Tensor> parts{features, t_emb, g_emb, a_tau.reshape({n, -1})};
  // On the fused path the head takes the parts as they are (nn/fused_mlp.h's column blocks):
  // no cat, and no input gradient for emb(tau) and a^tau, which need none.
  torch::Tensor v = config_.fused_kernels ? nn::fused_mlp(parts, head_->weights(), head_->biases())
                                          : head_->forward(torch::cat(parts, 1));
  return v.reshape({n, config_.chunk_len, config_.action_dim});
}

namespace {
// The condition branches a guidance rule evaluates, and the weight of each in the velocity it
// prescribes: eq (15) v = v_none + eta (v_pos - v_none) = (1 - eta) v_none + eta v_pos, and
// eq (17) v = (1 - eta+ + eta-) v_none + eta+ v_pos - eta- v_neg. The weights sum to one.
struct GuidanceBranches {
  std::vector<int64_t> branches;
  std::vector<double> weights;
};

GuidanceBranches guidance_branches(const GuidanceRule& rule) {
  switch (rule.kind) {
    case GuidanceKind::kPositive:
      return {{kBranchNone, kBranchPositive}, {1.0 - rule.eta, rule.eta}};
    case GuidanceKind::kFacd:
      return {{kBranchNone, kBranchPositive, kBranchNegative},
              {1.0 - rule.eta_plus + rule.eta_minus, rule.eta_plus, -rule.eta_minus}};
    default:
      return {{kBranchNone}, {1.0}};
  }
}
}  // namespace

torch::Tensor FlowPolicyImpl::guided_velocity(const torch::Tensor& features, const torch::Tensor& a_tau,
                                              const torch::Tensor& tau, const GuidanceRule& rule) {
  const int64_t n = a_tau.size(0);
  const GuidanceBranches g = guidance_branches(rule);
  const int64_t b = static_cast<int64_t>(g.branches.size());
  if (b == 1) return velocity(features, a_tau, tau, torch::full({n}, kBranchNone, torch::kInt64));
  // Branch-major stacking: rows [k n, (k+1) n) are branch k. One forward pass for all of them.
  torch::Tensor cond = torch::tensor(g.branches, torch::kInt64).repeat_interleave(n);
  torch::Tensor v = velocity(features.repeat({b, 1}), a_tau.repeat({b, 1, 1}), tau.reshape({-1}).repeat({b}), cond);
  // eq (15) / (17) as the weighted sum guidance_branches gives.
  std::vector<float> weight_values(g.weights.begin(), g.weights.end());
  torch::Tensor weights = torch::tensor(weight_values).reshape({b, 1, 1, 1});
  return (v.reshape({b, n, config_.chunk_len, config_.action_dim}) * weights).sum(0);
}

torch::Tensor FlowPolicyImpl::sample_from_noise(const torch::Tensor& features, const torch::Tensor& noise,
                                                const GuidanceRule& rule, int steps) {
  if (steps <= 0) throw Error("flow steps must be positive, got " + std::to_string(steps), {"", "", "flow_steps"});
  torch::NoGradGuard no_grad;
  const int64_t n = noise.size(0);
  const double dt = 1.0 / steps;
  // The same function as K Euler steps of guided_velocity, up to float summation order
  // (tested), in fewer and larger operations; at a rollout's batch sizes (tens of rows) the
  // cost of a step is mostly the number of operators, not their FLOPs.
  // (a) velocity() feeds [f(o); emb(tau); emb(g); a] to the head's first Linear. Its
  //     pre-activation is a sum of one term per part, each computed at the rate it changes:
  //     f(o) and emb(tau) once per call (tau is the same for every row), emb(g) once per
  //     branch, and only the action term per row and step.
  // (b) The guidance rule weighs the branches' velocities with weights that sum to one
  //     (guidance_branches), and the head's last layer is affine, so the guided velocity is
  //     the last layer applied to the same weighted sum of the branches' last hidden
  //     activations: one small matrix product per step instead of a velocity per branch and
  //     a chain of element-wise differences.
  const int64_t F = features.size(1), T = config_.time_embed_dim, G = config_.condition_embed_dim;
  const GuidanceBranches g = guidance_branches(rule);
  // Each step's tau as velocity() gets it: k * dt in double, stored as float.
  std::vector<float> tau_values(static_cast<size_t>(steps));
  for (int k = 0; k < steps; ++k) tau_values[static_cast<size_t>(k)] = static_cast<float>(k * dt);
  torch::Tensor step_embedding = time_embedding(torch::tensor(tau_values));
  // eq (11) puts noise at tau = 0 and data at tau = 1: integrate forward with Euler steps.
  torch::Tensor a = noise.reshape({n, -1}).to(torch::kFloat32).contiguous().clone();  // [n, H*A], standardised
  if (config_.fused_kernels) {
    euler_steps_fused(features.to(torch::kFloat32).contiguous(), step_embedding.contiguous(), g.branches, g.weights, dt,
                      a);
    return a.reshape(noise.sizes());
  }
  torch::nn::Linear first = head_->first_linear();
  const torch::Tensor& w = first->weight;  // [hidden, F + T + G + H*A]
  const int64_t width = w.size(0);
  torch::Tensor w_action = w.narrow(1, F + T + G, w.size(1) - F - T - G).t();
  const int64_t b = static_cast<int64_t>(g.branches.size());
  torch::Tensor cond_term = torch::matmul(condition_embedding_->forward(torch::tensor(g.branches, torch::kInt64)),
                                          w.narrow(1, F + T, G).t());  // [b, width]
  torch::Tensor time_term = torch::matmul(step_embedding, w.narrow(1, F, T).t());  // [K, width]
  if (b == 1) time_term = time_term + cond_term[0];                 // one branch: emb(g)'s term is fixed too
  torch::Tensor obs_term = torch::addmm(first->bias, features, w.narrow(1, 0, F).t());  // [n, width]
  torch::Tensor obs_time = obs_term.unsqueeze(0) + time_term.unsqueeze(1);             // [K, n, width]
  std::vector<float> weight_values(g.weights.begin(), g.weights.end());
  torch::Tensor weights = torch::tensor(weight_values).reshape({1, b});
  const bool hidden = head_->has_hidden_layers();
  torch::nn::Linear last = head_->last_linear();
  torch::Tensor w_last = last->weight.t();  // [width of the last hidden layer, H*A]
  for (int k = 0; k < steps; ++k) {
    torch::Tensor pre = torch::addmm(obs_time[k], a, w_action);  // [n, width]
    // Branch-major rows [j n, (j+1) n): branch j, as guided_velocity stacks them.
    if (b > 1) pre = (pre.unsqueeze(0) + cond_term.unsqueeze(1)).reshape({b * n, width});
    // Without hidden layers the first Linear is the whole head: pre is the velocity itself.
    torch::Tensor h = hidden ? head_->hidden_after_first_linear(pre) : pre;
    if (b > 1) h = torch::mm(weights, h.reshape({b, -1})).reshape({n, -1});  // eq (15) / (17)
    if (hidden) {
      a = torch::addmm(a, h, w_last, 1.0, dt).add_(last->bias, dt);  // a + dt (W h + bias)
    } else {
      a = a + dt * h;
    }
  }
  return a.reshape(noise.sizes());
}

void FlowPolicyImpl::euler_steps_fused(const torch::Tensor& features, const torch::Tensor& step_embedding,
                                       const std::vector<int64_t>& branches, const std::vector<double>& branch_weights,
                                       double dt, torch::Tensor& a) {
  // The fused path (PolicyConfig::fused_kernels): sample_from_noise's steps (a) and (b) with
  // products over weights packed once per call (nn/packed_gemm.h) and nn/mlp_kernel.h's fused
  // bias + GELU passes, one pass per layer and step, no LibTorch operator inside. The same
  // arithmetic as the reference loop in sample_from_noise, up to float summation order and the
  // erf of nn/vector_math.h (tested against it).
  const std::vector<torch::Tensor> weights = head_->weights(), biases = head_->biases();
  const size_t L = weights.size();
  const int64_t steps = step_embedding.size(0), n = a.size(0), chunk = a.size(1);
  const int64_t b = static_cast<int64_t>(branches.size());
  const int64_t in = weights[0].size(1), width = weights[0].size(0);
  const int64_t F = features.size(1), T = step_embedding.size(1), G = config_.condition_embed_dim;
  const int64_t action_offset = in - chunk;  // the action's columns of the first Linear, last in velocity()'s input
  int64_t widest = width;
  for (size_t l = 0; l + 1 < L; ++l) widest = std::max(widest, weights[l].size(0));
  const float* w0 = weights[0].data_ptr<float>();
  // (a)'s shares of the first layer's pre-activation: the bias and f(o) per row [n, width],
  // emb(tau) per step [K, width], emb(g) per branch [b, width] (for one branch folded into the
  // step's share); the rows of the condition embedding are its weight's, as the lookup reads.
  std::vector<float> obs_term(static_cast<size_t>(n * width)), time_term(static_cast<size_t>(steps * width));
  std::vector<float> cond(static_cast<size_t>(b * width));
  const float* bias0 = biases[0].data_ptr<float>();
  for (int64_t r = 0; r < n; ++r) std::copy(bias0, bias0 + width, obs_term.data() + r * width);
  nn::sgemm(false, true, n, width, F, 1.0f, features.data_ptr<float>(), F, w0, in, 1.0f, obs_term.data(), width);
  nn::sgemm(false, true, steps, width, T, 1.0f, step_embedding.data_ptr<float>(), T, w0 + F, in, 0.0f, time_term.data(),
            width);
  const torch::Tensor table = condition_embedding_->weight.contiguous();  // [3, G]
  for (int64_t j = 0; j < b; ++j)
    nn::sgemm(false, true, 1, width, G, 1.0f, table.data_ptr<float>() + branches[static_cast<size_t>(j)] * G, G,
              w0 + F + T, in, 0.0f, cond.data() + j * width, width);
  if (b == 1)
    for (int64_t k = 0; k < steps; ++k)
      for (int64_t c = 0; c < width; ++c) time_term[static_cast<size_t>(k * width + c)] += cond[static_cast<size_t>(c)];
  // Two buffers of [b n, widest] taking turns as a layer's input and output, and the mix.
  std::vector<float> buffer0(static_cast<size_t>(b * n * widest)), buffer1(buffer0.size());
  std::vector<float> mixed(static_cast<size_t>(n * widest));
  std::vector<float> weight(branch_weights.begin(), branch_weights.end());
  // Every product of the loop has the same weights: packed once per call (nn/packed_gemm.h),
  // the first layer's action columns, every hidden Linear after it and the last Linear. One
  // set per thread, so that concurrent samplers share nothing and the storage is reused.
  thread_local std::vector<nn::PackedWeight> packed;
  packed.resize(L);
  packed[0].pack(w0 + action_offset, width, chunk, in);
  for (size_t l = 1; l < L; ++l)
    packed[l].pack(weights[l].data_ptr<float>(), weights[l].size(0), weights[l].size(1), weights[l].size(1));
  float* pa = a.data_ptr<float>();
  const float step = static_cast<float>(dt);
  for (int64_t k = 0; k < steps; ++k) {
    // First layer: [f(o); emb(tau)] share (and emb(g)'s for one branch) + a W_action^T.
    float* pre = buffer0.data();
    const float* tk = time_term.data() + k * width;
    for (int64_t r = 0; r < n; ++r)
      for (int64_t c = 0; c < width; ++c) pre[r * width + c] = obs_term[static_cast<size_t>(r * width + c)] + tk[c];
    packed[0].multiply(pa, n, chunk, 1.0f, 1.0f, pre, width);
    if (L == 1) {
      // No hidden layers: the first Linear is the velocity; the branches mix linearly.
      for (int64_t i = 0; i < n * chunk; ++i) {
        float v = 0.0f;
        for (int64_t j = 0; j < b; ++j) v += weight[static_cast<size_t>(j)] * (pre[i] + (b > 1 ? cond[static_cast<size_t>(j * width + i % width)] : 0.0f));
        pa[i] += step * v;
      }
      continue;
    }
    // Branch-major rows [j n, (j + 1) n): branch j's emb(g) share added with the GELU.
    float* h = buffer1.data();
    if (b == 1) {
      std::swap(pre, h);
      nn::bias_gelu(h, n, width, width, nullptr, nullptr);
    } else {
      for (int64_t j = 0; j < b; ++j) {
        std::copy(pre, pre + n * width, h + j * n * width);
        nn::bias_gelu(h + j * n * width, n, width, width, cond.data() + j * width, nullptr);
      }
    }
    int64_t h_width = width;
    for (size_t l = 1; l + 1 < L; ++l) {
      float* next = h == buffer0.data() ? buffer1.data() : buffer0.data();
      const int64_t out = weights[l].size(0);
      packed[l].multiply(h, b * n, h_width, 1.0f, 0.0f, next, out);
      nn::bias_gelu(next, b * n, out, out, biases[l].data_ptr<float>(), nullptr);
      h = next;
      h_width = out;
    }
    // eq (15) / (17): the branches' last hidden activations weighed, branch by branch in order.
    const float* last_in = h;
    if (b > 1) {
      float* mix = mixed.data();
      for (int64_t i = 0; i < n * h_width; ++i) mix[i] = weight[0] * h[i];
      for (int64_t j = 1; j < b; ++j) {
        const float* hj = h + j * n * h_width;
        const float wj = weight[static_cast<size_t>(j)];
        for (int64_t i = 0; i < n * h_width; ++i) mix[i] += wj * hj[i];
      }
      last_in = mix;
    }
    // a <- a + dt (W h + bias).
    packed[L - 1].multiply(last_in, n, h_width, step, 1.0f, pa, chunk);
    const float* bias = biases[L - 1].data_ptr<float>();
    for (int64_t r = 0; r < n; ++r)
      for (int64_t c = 0; c < chunk; ++c) pa[r * chunk + c] += step * bias[c];
  }
}

torch::Tensor FlowPolicyImpl::act(const nn::ObsBatch& obs, const GuidanceRule& rule, int steps,
                                  at::Generator& generator) {
  torch::NoGradGuard no_grad;
  torch::Tensor features = encode(obs);
  torch::Tensor noise = torch::randn({features.size(0), config_.chunk_len, config_.action_dim}, generator,
                                     torch::TensorOptions().dtype(torch::kFloat32));
  return denormalize_actions(sample_from_noise(features, noise, rule, steps));
}

torch::Tensor FlowPolicyImpl::act_from_noise(const nn::ObsBatch& obs, const torch::Tensor& noise,
                                             const GuidanceRule& rule, int steps) {
  torch::NoGradGuard no_grad;
  torch::Tensor features = encode(obs);
  if (noise.dim() != 3 || noise.size(0) != features.size(0) || noise.size(1) != config_.chunk_len ||
      noise.size(2) != config_.action_dim) {
    throw Error("act: noise must be [" + std::to_string(features.size(0)) + ", " + std::to_string(config_.chunk_len) +
                ", " + std::to_string(config_.action_dim) + "]");
  }
  return denormalize_actions(sample_from_noise(features, noise, rule, steps));
}

void FlowPolicyImpl::fit_action_normalization(const torch::Tensor& actions) {
  if (actions.dim() != 2 || actions.size(1) != config_.action_dim || actions.size(0) == 0) {
    throw Error("action statistics need a non-empty [M, " + std::to_string(config_.action_dim) + "] tensor",
                {"", "", "actions"});
  }
  torch::NoGradGuard no_grad;
  torch::Tensor a = actions.to(torch::kFloat64);
  torch::Tensor mean = a.mean(0);
  torch::Tensor std = (a - mean).pow(2).mean(0).sqrt();  // population std
  std = torch::clamp_min(std, kActionStdFloor);
  action_mean_.copy_(mean.to(torch::kFloat32));
  action_std_.copy_(std.to(torch::kFloat32));
}

torch::Tensor FlowPolicyImpl::normalize_actions(const torch::Tensor& actions) const {
  return (actions - action_mean_) / action_std_;
}

torch::Tensor FlowPolicyImpl::denormalize_actions(const torch::Tensor& actions) const {
  return actions * action_std_ + action_mean_;
}

void FlowPolicyImpl::set_encoder_frozen(bool frozen) {
  encoder_frozen_ = frozen;
  for (auto& p : encoder_->parameters()) p.set_requires_grad(!frozen);
}

std::vector<torch::Tensor> FlowPolicyImpl::trainable_parameters() {
  std::vector<torch::Tensor> out;
  for (auto& p : parameters()) {
    if (p.requires_grad()) out.push_back(p);
  }
  return out;
}

}  // namespace pace

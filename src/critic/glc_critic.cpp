#include "critic/glc_critic.h"

#include <cmath>
#include <limits>
#include <set>

#include "core/error.h"
#include "nn/fused_mlp.h"
#include "nn/temporal_encoder_kernel.h"
#include "nn/window_attention.h"

namespace pace {

namespace {
constexpr double kMissingPhaseLogProb = -1e4;  // padding beyond a task's phases: exp() == 0
}

TaskHeadsImpl::TaskHeadsImpl(const CriticConfig& config, int64_t num_phases) : num_phases_(num_phases) {
  const int64_t h = config.hidden_dim;
  int64_t correction_in = config.num_bins;  // l_raw
  if (config.uses_phase()) {
    phase = register_module("phase", torch::nn::Linear(h, num_phases));
    correction_in += num_phases;  // z
  }
  if (config.uses_progress()) {
    int64_t progress_in = h;
    if (config.uses_phase()) {
      phase_embed = register_module(
          "phase_embed", torch::nn::Linear(torch::nn::LinearOptions(num_phases, config.phase_embed_dim).bias(false)));
      progress_in += config.phase_embed_dim;  // [h; E^T z]
    }
    progress = register_module("progress", torch::nn::Linear(progress_in, 1));
    correction_in += 1;  // p
  }
  correction = register_module("correction", nn::Mlp(correction_in, std::vector<int64_t>{config.correction_hidden}, 1));
  // Delta starts at 0, so stage 2 starts from C_hat = C_raw.
  correction->zero_init_output();
}

GlcCriticImpl::GlcCriticImpl(const CriticConfig& config, const nn::ObservationLayout& layout,
                             const std::vector<CriticTask>& tasks)
    : config_(config), tasks_(tasks) {
  config_.validate();
  if (tasks_.empty()) throw Error("a critic needs at least one task");
  encoder_ = register_module("encoder",
                             nn::ObservationEncoder(nn::encoder_options(config_.encoder, layout, config_.frame_dim)));
  const int64_t F = config_.frame_dim;
  base_ = register_module("base", nn::Mlp(F, std::vector<int64_t>{config_.base_hidden}, config_.num_bins));
  // Bin centres b_j = j / (B-1), as CostBins.
  centres_ = register_buffer("bin_centres", torch::linspace(0.0, 1.0, config_.num_bins));
  if (config_.learn_lambda) {
    lambda_ = register_parameter("lambda", torch::full({}, config_.lambda));
  } else {
    lambda_ = register_buffer("lambda", torch::full({}, config_.lambda));
  }
  if (!config_.uses_correction()) return;

  int64_t fused_in = 0;
  if (config_.uses_temporal()) {
    const int64_t W = 2 * config_.window_radius + 1;
    torch::Tensor offsets = torch::arange(-config_.window_radius, config_.window_radius + 1, torch::kFloat32);
    positions_ = register_parameter(
        "positions", nn::sinusoidal_embedding(offsets, F % 2 == 0 ? F : F + 1).narrow(1, 0, F).clone().reshape({W, F}));
    auto layer = torch::nn::TransformerEncoderLayer(torch::nn::TransformerEncoderLayerOptions(F, config_.temporal_heads)
                                                        .dim_feedforward(config_.temporal_ff)
                                                        .dropout(config_.dropout)
                                                        .activation(torch::kGELU));
    temporal_ = register_module("temporal", torch::nn::TransformerEncoder(
                                                torch::nn::TransformerEncoderOptions(layer, config_.temporal_layers)));
  }
  fused_in += F;  // h_temp, or f_t itself without temporal aggregation
  if (config_.uses_motion()) {
    motion_ = register_module("motion", nn::Mlp(3 * F, std::vector<int64_t>{config_.motion_dim}, config_.motion_dim));
    fused_in += config_.motion_dim;
  }
  fuse_ = register_module("fuse", nn::Mlp(fused_in, std::vector<int64_t>{config_.hidden_dim}, config_.hidden_dim));
  heads_ = register_module("heads", torch::nn::ModuleList());
  for (const auto& task : tasks_) {
    if (task.num_phases < 1) throw Error("task " + std::to_string(task.task_id) + " needs at least one phase");
    TaskHeads heads(config_, task.num_phases);
    heads_->push_back(heads);
    task_heads_.push_back(heads);
  }
}

std::vector<torch::Tensor> GlcCriticImpl::correction_parameters() {
  std::vector<torch::Tensor> params;
  for (auto& heads : task_heads_) {
    for (auto& p : heads->correction->parameters()) params.push_back(p);
  }
  if (config_.learn_lambda) params.push_back(lambda_);
  return params;
}

std::vector<torch::Tensor> GlcCriticImpl::stage1_parameters() {
  std::set<const void*> correction;
  for (auto& p : correction_parameters()) correction.insert(p.unsafeGetTensorImpl());
  std::vector<torch::Tensor> params;
  for (auto& p : parameters()) {
    if (!correction.count(p.unsafeGetTensorImpl())) params.push_back(p);
  }
  return params;
}

CriticOutput GlcCriticImpl::forward(const CriticInput& input) {
  const int64_t C = input.chunks, L = input.chunk_len, ctx = input.context;
  const int64_t N = C * L;
  if (ctx < config_.context_radius()) {
    throw Error("critic input has " + std::to_string(ctx) + " context frames, the model needs " +
                std::to_string(config_.context_radius()));
  }
  torch::Tensor f_all = encoder_->forward(input.frames);  // [C*(L+2ctx), F]
  const int64_t F = f_all.size(1);
  f_all = f_all.reshape({C, L + 2 * ctx, F});
  torch::Tensor f_t = f_all.narrow(1, ctx, L).reshape({N, F});

  CriticOutput out;
  if (!base_forward(f_t, /*fused_mlps=*/false, out)) return out;

  std::vector<torch::Tensor> fused;
  if (config_.uses_temporal()) {
    // eq (3): windows of 2r+1 positions around every centre, built by unfold (no copies per frame).
    const int64_t r = config_.window_radius, W = 2 * r + 1;
    torch::Tensor span = f_all.narrow(1, ctx - r, L + 2 * r);                // [C, L+2r, F]
    torch::Tensor window_view = span.unfold(1, W, 1).permute({0, 1, 3, 2});  // [C, L, W, F], a view
    torch::Tensor pad = input.outside.narrow(1, ctx - r, L + 2 * r).unfold(1, W, 1).reshape({N, W}).clone();
    // The centre token is never masked: a centre past the episode's end (its loss is masked
    // by the caller) would otherwise attend to nothing and produce NaN.
    pad.select(1, r).fill_(false);
    // [N, W, F]. Without a gradient the positions are added to the view directly (the same
    // additions, one pass instead of a copy and a pass); training keeps the graph it was
    // tested with.
    torch::Tensor src = torch::GradMode::is_enabled() ? window_view.reshape({N, W, F}) + positions_.unsqueeze(0)
                                                      : (window_view + positions_).reshape({N, W, F});
    const bool dropout_active = is_training() && config_.dropout > 0.0;
    if (dropout_active || config_.temporal_layers == 0) {
      fused.push_back(dropout_active ? temporal_centre_reference(src, pad) : temporal_centre(src, pad));  // h_temp
    } else {
      fused.push_back(temporal_centre(src, pad, first_layer_projection(span)));  // h_temp
    }
  } else {
    fused.push_back(f_t);
  }
  if (config_.uses_motion()) {
    torch::Tensor prev_out = input.outside.narrow(1, ctx - 1, L).reshape({N, 1});
    torch::Tensor next_out = input.outside.narrow(1, ctx + 1, L).reshape({N, 1});
    fused.push_back(motion_->forward(motion_input(f_t, f_all.narrow(1, ctx - 1, L).reshape({N, F}),
                                                  f_all.narrow(1, ctx + 1, L).reshape({N, F}), prev_out, next_out)));
  }
  torch::Tensor h = fuse_->forward(torch::cat(fused, 1));  // h_t = MLP_p([h_temp; h_motion])
  task_heads_forward(h, input.head, /*fused=*/false, out);
  return out;
}

bool GlcCriticImpl::base_forward(const torch::Tensor& f_t, bool fused_mlps, CriticOutput& out) {
  // eq (6): single frame only.
  out.logits = fused_mlps ? nn::fused_mlp(f_t, base_->weights(), base_->biases()) : base_->forward(f_t);
  out.cost_raw = torch::softmax(out.logits, 1).matmul(centres_);
  if (config_.uses_correction()) return true;
  out.delta = torch::zeros_like(out.cost_raw);
  out.cost_hat = out.cost_raw;
  return false;
}

torch::Tensor GlcCriticImpl::motion_input(const torch::Tensor& f_t, const torch::Tensor& prev,
                                          const torch::Tensor& next, const torch::Tensor& prev_outside,
                                          const torch::Tensor& next_outside) {
  // eq (4): [f_t; f_t - f_{t-1}; f_{t+1} - f_t].
  torch::Tensor p = torch::where(prev_outside, f_t, prev);
  torch::Tensor n = torch::where(next_outside, f_t, next);
  return torch::cat({f_t, f_t - p, n - f_t}, 1);
}

void GlcCriticImpl::task_heads_forward(const torch::Tensor& h, const torch::Tensor& head, bool fused_mlps,
                                       CriticOutput& out) {
  const int64_t N = h.size(0);
  auto mlp = [&](nn::Mlp& m, const torch::Tensor& x) {
    return fused_mlps ? nn::fused_mlp(x, m->weights(), m->biases()) : m->forward(x);
  };
  int64_t max_phases = 1;
  for (const auto& t : tasks_) max_phases = std::max(max_phases, t.num_phases);
  out.delta = torch::zeros({N}, h.options());
  if (config_.uses_phase()) out.phase_log_probs = torch::full({N, max_phases}, kMissingPhaseLogProb, h.options());
  if (config_.uses_progress()) out.progress = torch::zeros({N}, h.options());
  for (size_t k = 0; k < task_heads_.size(); ++k) {
    torch::Tensor idx = (head == static_cast<int64_t>(k)).nonzero().squeeze(1);
    if (idx.numel() == 0) continue;
    TaskHeads& heads = task_heads_[k];
    torch::Tensor hk = h.index_select(0, idx);
    std::vector<torch::Tensor> g_in{out.logits.index_select(0, idx)};  // l_raw
    torch::Tensor z;
    if (config_.uses_phase()) {
      torch::Tensor log_z = torch::log_softmax(heads->phase->forward(hk), 1);  // eq (5), z = softmax(W_z h)
      z = log_z.exp();
      const int64_t K = heads->num_phases();
      torch::Tensor padded =
          K < max_phases
              ? torch::cat({log_z, torch::full({idx.size(0), max_phases - K}, kMissingPhaseLogProb, hk.options())}, 1)
              : log_z;
      out.phase_log_probs = out.phase_log_probs.index_copy(0, idx, padded);
      g_in.push_back(z);
    }
    if (config_.uses_progress()) {
      torch::Tensor p_in = config_.uses_phase() ? torch::cat({hk, heads->phase_embed->forward(z)}, 1) : hk;
      torch::Tensor pk =
          torch::sigmoid(heads->progress->forward(p_in)).squeeze(1);  // eq (5), p = sigmoid(W_p [h; E^T z])
      out.progress = out.progress.index_copy(0, idx, pk);
      g_in.push_back(pk.unsqueeze(1));
    }
    torch::Tensor dk = mlp(heads->correction, torch::cat(g_in, 1)).squeeze(1);  // eq (7), Delta = G([l_raw; z; p])
    out.delta = out.delta.index_copy(0, idx, dk);
  }
  out.cost_hat = out.cost_raw + lambda_ * out.delta;  // eq (7)
}

CriticOutput GlcCriticImpl::forward_labelling(const CriticInput& input, const torch::Tensor& centres) {
  if (torch::GradMode::is_enabled()) throw Error("the critic's fused labelling pass has no gradient (NoGradGuard)");
  if (is_training() && config_.dropout > 0.0) throw Error("the critic's fused labelling pass needs dropout off (eval)");
  const int64_t C = input.chunks, L = input.chunk_len, ctx = input.context, S = L + 2 * ctx;
  if (ctx < config_.context_radius()) {
    throw Error("critic input has " + std::to_string(ctx) + " context frames, the model needs " +
                std::to_string(config_.context_radius()));
  }
  torch::Tensor f_all = encoder_->forward(input.frames).contiguous();  // [C S, F]
  const int64_t F = f_all.size(1);
  const torch::Tensor index = centres.to(torch::kInt64).contiguous();
  const torch::Tensor chunk = index.div(L, "floor"), offset = index - chunk * L;  // centre (c, l): frame ctx + l of c
  const torch::Tensor row = chunk * S + ctx + offset;                             // its row of f_all
  const torch::Tensor f_t = f_all.index_select(0, row);

  auto mlp = [](nn::Mlp& m, const torch::Tensor& x) { return nn::fused_mlp(x, m->weights(), m->biases()); };
  CriticOutput out;
  if (!base_forward(f_t, /*fused_mlps=*/true, out)) return out;
  std::vector<torch::Tensor> fused;
  if (config_.uses_temporal()) {
    fused.push_back(temporal_centre_fused(f_all.view({C, S, F}), input.outside, ctx, chunk, offset));  // h_temp, eq (3)
  } else {
    fused.push_back(f_t);
  }
  if (config_.uses_motion()) {
    const torch::Tensor outside = input.outside.reshape({C * S});
    fused.push_back(mlp(motion_, motion_input(f_t, f_all.index_select(0, row - 1), f_all.index_select(0, row + 1),
                                              outside.index_select(0, row - 1).unsqueeze(1),
                                              outside.index_select(0, row + 1).unsqueeze(1))));
  }
  torch::Tensor h = mlp(fuse_, torch::cat(fused, 1));  // h_t = MLP_p([h_temp; h_motion])
  task_heads_forward(h, input.head.index_select(0, index), /*fused=*/true, out);
  return out;
}

torch::Tensor GlcCriticImpl::temporal_centre_fused(const torch::Tensor& frames, const torch::Tensor& outside,
                                                   int64_t context, const torch::Tensor& chunk,
                                                   const torch::Tensor& offset) {
  const int64_t S = frames.size(1), F = frames.size(2), r = config_.window_radius, W = 2 * r + 1;
  const int64_t M = chunk.size(0);
  // Window of centre (c, l): frames context - r + l .. context + r + l of chunk c.
  const torch::Tensor first = (offset + (context - r)).contiguous();
  torch::Tensor pad = outside.to(torch::kBool).unfold(1, W, 1).reshape({-1, W});  // [C (S - W + 1), W]
  pad = pad.index_select(0, chunk * (S - W + 1) + first).contiguous();
  pad.select(1, r).fill_(false);  // as forward(): the centre token is never masked
  std::vector<nn::EncoderLayerWeights> layers;
  for (const auto& module : *temporal_->layers) {
    auto layer = module->as<torch::nn::TransformerEncoderLayerImpl>();
    auto ptr = [](const torch::Tensor& t) {
      if (!t.is_contiguous() || t.scalar_type() != torch::kFloat32) throw Error("TempEnc parameters must be float");
      return t.data_ptr<float>();
    };
    nn::EncoderLayerWeights w;
    w.in_proj_weight = ptr(layer->self_attn->in_proj_weight);
    w.in_proj_bias = ptr(layer->self_attn->in_proj_bias);
    w.out_proj_weight = ptr(layer->self_attn->out_proj->weight);
    w.out_proj_bias = ptr(layer->self_attn->out_proj->bias);
    w.linear1_weight = ptr(layer->linear1->weight);
    w.linear1_bias = ptr(layer->linear1->bias);
    w.linear2_weight = ptr(layer->linear2->weight);
    w.linear2_bias = ptr(layer->linear2->bias);
    w.norm1_weight = ptr(layer->norm1->weight);
    w.norm1_bias = ptr(layer->norm1->bias);
    w.norm2_weight = ptr(layer->norm2->weight);
    w.norm2_bias = ptr(layer->norm2->bias);
    w.norm1_eps = static_cast<float>(layer->norm1->options.eps());
    w.norm2_eps = static_cast<float>(layer->norm2->options.eps());
    w.feed_forward = layer->linear1->weight.size(0);
    layers.push_back(w);
  }
  const torch::Tensor chunk_index = chunk.contiguous();
  nn::TemporalWindows windows;
  windows.frames = frames.data_ptr<float>();
  windows.chunks = frames.size(0);
  windows.chunk_frames = S;
  windows.chunk_stride = frames.stride(0);
  windows.positions = positions_.data_ptr<float>();
  windows.radius = r;
  windows.windows = M;
  windows.chunk = chunk_index.data_ptr<int64_t>();
  windows.first = first.data_ptr<int64_t>();
  windows.padding = pad.data_ptr<bool>();
  torch::Tensor h_temp = torch::empty({M, F}, frames.options());
  nn::temporal_encoder_centres(windows, layers, {F, config_.temporal_heads}, h_temp.data_ptr<float>());
  return h_temp;
}

torch::Tensor GlcCriticImpl::temporal_centre_reference(const torch::Tensor& windows, const torch::Tensor& pad) {
  torch::Tensor encoded = temporal_->forward(windows.transpose(0, 1), /*src_mask=*/{}, /*src_key_padding_mask=*/pad);
  return encoded.select(0, config_.window_radius);
}

GlcCriticImpl::FirstLayerProjection GlcCriticImpl::first_layer_projection(const torch::Tensor& span) {
  if (temporal_->layers->size() == 0) throw Error("the temporal encoder has no layers to project for");
  auto layer = temporal_->layers[0]->as<torch::nn::TransformerEncoderLayerImpl>();
  const torch::Tensor& w_in = layer->self_attn->in_proj_weight;       // [3F, F]
  return {torch::linear(span, w_in, layer->self_attn->in_proj_bias),  // [C, L + 2r, 3F]
          torch::matmul(positions_, w_in.t())};                       // [W, 3F]
}

torch::Tensor GlcCriticImpl::FirstLayerProjection::windows() const {
  const int64_t W = per_position.size(0), C = per_frame.size(0), L = per_frame.size(1) - (W - 1);
  // Window l of chunk c holds span frames l .. l + 2r: unfold, as forward() builds the windows.
  torch::Tensor qkv = per_frame.unfold(1, W, 1).permute({0, 1, 3, 2}) + per_position;  // [C, L, W, 3F]
  return qkv.reshape({C * L, W, qkv.size(3)});
}

torch::Tensor GlcCriticImpl::temporal_centre(const torch::Tensor& windows, const torch::Tensor& pad,
                                             const FirstLayerProjection& first) {
  const int64_t F = windows.size(2);
  const int64_t H = config_.temporal_heads, d = F / H, r = config_.window_radius;
  const double scaling = 1.0 / std::sqrt(static_cast<double>(d));  // as MultiheadAttention scales q
  const int64_t num_layers = static_cast<int64_t>(temporal_->layers->size());
  if (num_layers == 0) return windows.select(1, r);
  torch::Tensor x = windows.contiguous();  // [N, W, F]
  for (int64_t l = 0; l < num_layers; ++l) {
    auto layer = temporal_->layers[static_cast<size_t>(l)]->as<torch::nn::TransformerEncoderLayerImpl>();
    auto& attn = layer->self_attn;
    const torch::Tensor& w_in = attn->in_proj_weight;  // [3F, F]: q, k, v
    const torch::Tensor& b_in = attn->in_proj_bias;
    const bool last = l + 1 == num_layers;
    torch::Tensor q, k, v, rows;  // rows: the inputs of the rows this layer outputs
    const bool projected = l == 0 && first.defined();
    // Labelling: the first layer's attention reads the projection's two parts (the same bits).
    const bool unfolded = projected && !(torch::GradMode::is_enabled() &&
                                         (first.per_frame.requires_grad() || first.per_position.requires_grad()));
    torch::Tensor context;
    if (unfolded) {
      rows = last ? x.select(1, r) : x;
      context = nn::window_attention_unfolded(first.per_frame, first.per_position, scaling, pad, H, last ? r : -1);
    } else if (projected && last) {  // a single layer: the centre's query of the given projection
      const torch::Tensor first_qkv = first.windows();
      rows = x.select(1, r);
      q = first_qkv.select(1, r).narrow(-1, 0, F).unsqueeze(1) * scaling;  // [N, 1, F]
      k = first_qkv.narrow(-1, F, F), v = first_qkv.narrow(-1, 2 * F, F);
    } else if (!last) {
      torch::Tensor qkv = projected ? first.windows() : torch::linear(x, w_in, b_in);  // [N, W, 3F], one GEMM
      auto parts = qkv.chunk(3, -1);
      q = parts[0] * scaling, k = parts[1], v = parts[2];
      rows = x;
    } else {
      // Keys and values of every token, the query of the centre token alone.
      rows = x.select(1, r);                                                                       // [N, F]
      q = torch::linear(rows, w_in.narrow(0, 0, F), b_in.narrow(0, 0, F)).unsqueeze(1) * scaling;  // [N, 1, F]
      torch::Tensor kv = torch::linear(x, w_in.narrow(0, F, 2 * F), b_in.narrow(0, F, 2 * F));     // [N, W, 2F]
      auto parts = kv.chunk(2, -1);
      k = parts[0], v = parts[1];
    }
    // softmax(q k^T, padding keys at -inf) v per head, heads side by side: [N, Q, F].
    if (!unfolded) context = nn::window_attention(q, k, v, pad, H);
    torch::Tensor attended = attn->out_proj->forward(context);
    if (last) attended = attended.squeeze(1);
    // Post-norm as TransformerEncoderLayer: norm1(x + attn), then norm2(. + FF(.)), GELU.
    torch::Tensor y = layer->norm1->forward(rows + attended);
    y = layer->norm2->forward(y + layer->linear2->forward(torch::gelu(layer->linear1->forward(y))));
    x = y;
  }
  return x;  // [N, F]: the last layer's centre rows
}

torch::Tensor two_hot_targets(const torch::Tensor& cost_norm, int64_t num_bins) {
  torch::Tensor x = cost_norm.to(torch::kFloat32).clamp(0.0, 1.0) * static_cast<double>(num_bins - 1);
  torch::Tensor lower = x.floor().clamp_max(static_cast<double>(num_bins - 2)).to(torch::kInt64);
  torch::Tensor upper_weight = x - lower.to(torch::kFloat32);
  torch::Tensor target = torch::zeros({x.size(0), num_bins}, x.options());
  target.scatter_(1, lower.unsqueeze(1), (1.0 - upper_weight).unsqueeze(1));
  target.scatter_(1, (lower + 1).unsqueeze(1), upper_weight.unsqueeze(1));
  return target;
}

}  // namespace pace

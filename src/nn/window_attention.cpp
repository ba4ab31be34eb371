#include "nn/window_attention.h"

#include <ATen/Parallel.h>

#include "core/error.h"
#include "nn/window_attention_kernel.h"

namespace pace::nn {

namespace {

// A float CPU tensor [N, T, F] with a contiguous last dimension (copied if it is not).
torch::Tensor token_major(const torch::Tensor& t, const char* what) {
  if (t.dim() != 3 || t.scalar_type() != torch::kFloat32 || !t.device().is_cpu()) {
    throw Error(std::string("window attention: ") + what + " must be a float CPU tensor [N, tokens, features]");
  }
  return t.stride(2) == 1 ? t : t.contiguous();
}

TokenArray tokens(const torch::Tensor& t) { return {t.data_ptr<float>(), t.stride(0), t.stride(1)}; }

// Windows are independent, in both passes: they are split over LibTorch's pool in blocks (run
// inline inside a parallel region, e.g. Critic::predict's concurrent passes, or at one
// thread). Each window's arithmetic is the same whatever the split, so the bits are too.
constexpr int64_t kWindowsPerTask = 32;

TokenArray from_window(const TokenArray& a, int64_t first) {
  TokenArray out = a;
  out.first += first;
  return out;
}

void forward_in_blocks(const TokenArray& q, const TokenArray& k, const TokenArray& v, const bool* padding,
                       const WindowAttentionShape& s, float* probs, float* context) {
  const int64_t F = s.heads * s.head_dim;
  at::parallel_for(0, s.windows, kWindowsPerTask, [&](int64_t begin, int64_t end) {
    WindowAttentionShape part = s;
    part.windows = end - begin;
    window_attention_forward(from_window(q, begin), from_window(k, begin), from_window(v, begin),
                             padding ? padding + begin * s.keys : nullptr, part,
                             probs ? probs + begin * s.heads * s.queries * s.keys : nullptr,
                             context + begin * s.queries * F);
  });
}

void backward_in_blocks(const TokenArray& q, const TokenArray& k, const TokenArray& v, const float* probs,
                        const float* grad_context, const WindowAttentionShape& s, float* grad_q, float* grad_k,
                        float* grad_v) {
  const int64_t F = s.heads * s.head_dim;
  at::parallel_for(0, s.windows, kWindowsPerTask, [&](int64_t begin, int64_t end) {
    WindowAttentionShape part = s;
    part.windows = end - begin;
    window_attention_backward(from_window(q, begin), from_window(k, begin), from_window(v, begin),
                              probs + begin * s.heads * s.queries * s.keys, grad_context + begin * s.queries * F, part,
                              grad_q + begin * s.queries * F, grad_k + begin * s.keys * F, grad_v + begin * s.keys * F);
  });
}

// The shape of N windows of `queries` queries and `keys` keys, F features in `heads` heads; a
// pace::Error unless the heads split the features and the padding (if any) is [N, keys].
WindowAttentionShape checked_shape(int64_t N, int64_t queries, int64_t keys, int64_t F, int64_t heads,
                                   const torch::Tensor& padding) {
  if (heads <= 0 || F % heads != 0) {
    throw Error("window attention: " + std::to_string(F) + " features do not split into " + std::to_string(heads) +
                " heads");
  }
  if (padding.defined() && (padding.dim() != 2 || padding.size(0) != N || padding.size(1) != keys)) {
    throw Error("window attention: key padding must be [windows, keys]");
  }
  return {N, queries, keys, heads, F / heads};
}

WindowAttentionShape shape_of(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                              const torch::Tensor& padding, int64_t heads) {
  const int64_t N = q.size(0), F = q.size(2);
  if (k.size(0) != N || v.size(0) != N || k.size(2) != F || v.size(2) != F || v.size(1) != k.size(1)) {
    throw Error("window attention: q, k and v disagree in windows, tokens or features");
  }
  return checked_shape(N, q.size(1), k.size(1), F, heads, padding);
}

torch::Tensor padding_of(const torch::Tensor& key_padding) {
  if (!key_padding.defined()) return {};
  return key_padding.to(torch::kBool).contiguous();
}

// The forward pass, with or without the softmax a backward needs.
struct ForwardResult {
  torch::Tensor q, k, v;  // the inputs as the kernel read them (copied if their last dimension was strided)
  torch::Tensor probs;    // [N, H, Q, W], defined iff keep_probs
  torch::Tensor context;  // [N, Q, H * d]
};

ForwardResult run_forward(const torch::Tensor& q_in, const torch::Tensor& k_in, const torch::Tensor& v_in,
                          const torch::Tensor& key_padding, int64_t heads, bool keep_probs) {
  ForwardResult r{token_major(q_in, "q"), token_major(k_in, "k"), token_major(v_in, "v"), {}, {}};
  torch::Tensor padding = padding_of(key_padding);
  const WindowAttentionShape s = shape_of(r.q, r.k, r.v, padding, heads);
  if (keep_probs) r.probs = torch::empty({s.windows, s.heads, s.queries, s.keys}, r.q.options());
  r.context = torch::empty({s.windows, s.queries, s.heads * s.head_dim}, r.q.options());
  forward_in_blocks(tokens(r.q), tokens(r.k), tokens(r.v), padding.defined() ? padding.data_ptr<bool>() : nullptr, s,
                    keep_probs ? r.probs.data_ptr<float>() : nullptr, r.context.data_ptr<float>());
  return r;
}

class WindowAttentionFunction : public torch::autograd::Function<WindowAttentionFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, const torch::Tensor& key_padding, int64_t heads) {
    ForwardResult r = run_forward(q, k, v, key_padding, heads, /*keep_probs=*/true);
    ctx->save_for_backward({r.q, r.k, r.v, r.probs});
    ctx->saved_data["heads"] = heads;
    return r.context;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grad_outputs) {
    // The backward is raw arithmetic on the saved tensors, not LibTorch operators: it builds
    // no graph, so a second derivative (create_graph) would silently miss its terms.
    if (torch::GradMode::is_enabled()) {
      throw Error("window attention has no second derivative (backward with create_graph)");
    }
    const auto saved = ctx->get_saved_variables();
    const torch::Tensor &q = saved[0], &k = saved[1], &v = saved[2], &probs = saved[3];
    const WindowAttentionShape s = shape_of(q, k, v, {}, ctx->saved_data["heads"].toInt());
    torch::Tensor grad_context = grad_outputs[0].contiguous();
    torch::Tensor grad_q = torch::empty({s.windows, s.queries, s.heads * s.head_dim}, q.options());
    torch::Tensor grad_k = torch::empty({s.windows, s.keys, s.heads * s.head_dim}, q.options());
    torch::Tensor grad_v = torch::empty_like(grad_k);
    backward_in_blocks(tokens(q), tokens(k), tokens(v), probs.data_ptr<float>(), grad_context.data_ptr<float>(), s,
                       grad_q.data_ptr<float>(), grad_k.data_ptr<float>(), grad_v.data_ptr<float>());
    return {grad_q, grad_k, grad_v, torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor window_attention_unfolded(const torch::Tensor& frame_projection, const torch::Tensor& position_projection,
                                        double q_scale, const torch::Tensor& key_padding, int64_t heads,
                                        int64_t query_token) {
  if (torch::GradMode::is_enabled() && (frame_projection.requires_grad() || position_projection.requires_grad())) {
    throw Error("window attention over unfolded projections is for inference: it has no gradient");
  }
  if (frame_projection.dim() != 3 || position_projection.dim() != 2 ||
      frame_projection.scalar_type() != torch::kFloat32 || position_projection.scalar_type() != torch::kFloat32 ||
      !frame_projection.device().is_cpu() || !position_projection.device().is_cpu()) {
    throw Error("window attention: the projections must be float CPU tensors [chunks, frames, 3F] and [W, 3F]");
  }
  const torch::Tensor frames = frame_projection.stride(2) == 1 ? frame_projection : frame_projection.contiguous();
  const torch::Tensor positions = position_projection.contiguous();
  const int64_t C = frames.size(0), W = positions.size(0), L = frames.size(1) - (W - 1);
  const int64_t three_f = frames.size(2);
  if (L <= 0 || three_f % 3 != 0 || positions.size(1) != three_f) {
    throw Error("window attention: projections of " + std::to_string(frames.size(1)) + " frames and " +
                std::to_string(W) + " positions (" + std::to_string(three_f) + " wide) do not make windows");
  }
  if (query_token >= W)
    throw Error("window attention: query token " + std::to_string(query_token) + " of " + std::to_string(W));
  const int64_t F = three_f / 3, N = C * L;
  torch::Tensor padding = padding_of(key_padding);
  // Window n = (c, l): frames l .. l + W - 1 of chunk c; q, k and v are the thirds of a token.
  auto array = [&](int64_t part, int64_t token, float scale) {
    TokenArray a;
    a.data = frames.data_ptr<float>() + part * F + token * frames.stride(1);
    a.window_stride = frames.stride(1);
    a.token_stride = frames.stride(1);
    a.windows_per_group = L;
    a.group_stride = frames.stride(0);
    a.position = positions.data_ptr<float>() + part * F + token * three_f;
    a.position_stride = three_f;
    a.scale = scale;
    return a;
  };
  const WindowAttentionShape s = checked_shape(N, query_token < 0 ? W : 1, W, F, heads, padding);
  torch::Tensor context = torch::empty({N, s.queries, F}, frames.options());
  forward_in_blocks(array(0, std::max<int64_t>(query_token, 0), static_cast<float>(q_scale)), array(1, 0, 1.0f),
                    array(2, 0, 1.0f), padding.defined() ? padding.data_ptr<bool>() : nullptr, s, nullptr,
                    context.data_ptr<float>());
  return context;
}

torch::Tensor window_attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& key_padding, int64_t heads) {
  const bool needs_grad =
      torch::GradMode::is_enabled() && (q.requires_grad() || k.requires_grad() || v.requires_grad());
  if (needs_grad) return WindowAttentionFunction::apply(q, k, v, key_padding, heads);
  // Inference (labelling): no graph, and no softmax kept for a backward pass.
  return run_forward(q, k, v, key_padding, heads, /*keep_probs=*/false).context;
}

}  // namespace pace::nn

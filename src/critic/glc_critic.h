#pragma once
// The GLC-Critic module, paper eq (3)-(7). Learning code only (includes LibTorch).
//
//   f = E_v(o)                                  frame encoder (nn/observation_encoder.h)
//   h_temp = TempEnc([f_{t-r} .. f_{t+r}] + pos)  eq (3), centre token's output
//   h_motion = MLP_m([f_t; f_t - f_{t-1}; f_{t+1} - f_t])   eq (4)
//   h = MLP_p([h_temp; h_motion])
//   z = softmax(W_z^k h),  p = sigmoid(W_p^k [h; E^k z])    eq (5), per task k
//   l_raw = F_theta(f_t),  C_raw = sum_j b_j softmax(l_raw)_j   eq (6), shared bins
//   C_hat = C_raw + lambda G_psi^k([l_raw; z; p])            eq (7), per task k
//
// Input is a batch of chunks: each chunk is L consecutive centres of one episode plus
// `context` frames on each side, gathered with clamped indices (so a missing neighbour at an
// episode edge repeats the edge frame and its motion difference is zero) and flagged
// `outside` so TempEnc masks them as padding keys.
#include <torch/torch.h>

#include <vector>

#include "critic/critic_config.h"
#include "nn/mlp.h"
#include "nn/observation_encoder.h"

namespace pace {

struct CriticInput {
  nn::ObsBatch frames;    // chunks * (chunk_len + 2 context) frames, chunk-major
  torch::Tensor outside;  // [chunks, chunk_len + 2 context] bool: position outside its episode
  torch::Tensor head;     // [chunks * chunk_len] int64: task-head index of each centre
  int64_t chunks = 0;
  int64_t chunk_len = 0;
  int64_t context = 0;
};

struct CriticOutput {
  torch::Tensor logits;           // [N, B] l_raw
  torch::Tensor cost_raw;         // [N] normalised C_raw
  torch::Tensor delta;            // [N] G_psi output (zeros for the raw variant)
  torch::Tensor cost_hat;         // [N] normalised C_hat
  torch::Tensor phase_log_probs;  // [N, K_max] log z, -1e4 beyond a task's phases; undefined without a phase head
  torch::Tensor progress;         // [N] p; undefined without a progress head
};

// One task's heads: W_z, E, W_p and G_psi.
class TaskHeadsImpl : public torch::nn::Module {
 public:
  TaskHeadsImpl(const CriticConfig& config, int64_t num_phases);
  int64_t num_phases() const { return num_phases_; }
  torch::nn::Linear phase{nullptr};        // W_z^k
  torch::nn::Linear phase_embed{nullptr};  // E^k (no bias: E^T z)
  torch::nn::Linear progress{nullptr};     // W_p^k
  nn::Mlp correction{nullptr};             // G_psi^k

 private:
  int64_t num_phases_;
};
TORCH_MODULE(TaskHeads);

class GlcCriticImpl : public torch::nn::Module {
 public:
  GlcCriticImpl(const CriticConfig& config, const nn::ObservationLayout& layout, const std::vector<CriticTask>& tasks);
  CriticOutput forward(const CriticInput& input);
  // Labelling's native path (CriticConfig::fused_kernels): forward()'s outputs for the centres
  // `centres` alone ([M] int64, indices into the input's C L centres; a padding centre's work
  // is skipped), rows in that order. Inference only: under a NoGradGuard, with dropout off (a
  // pace::Error otherwise). E_v and the heads' small Linears stay LibTorch's; the TempEnc is
  // nn/temporal_encoder_kernel.h over the encoder's frames, the MLPs (F_theta, MLP_m, MLP_p,
  // G_psi) nn::fused_mlp. Equal to forward() within float tolerance, not bit for bit (the
  // deviations are those two kernels'; tests/critic/test_critic_labelling.cpp).
  CriticOutput forward_labelling(const CriticInput& input, const torch::Tensor& centres);

  const CriticConfig& config() const { return config_; }
  const std::vector<CriticTask>& tasks() const { return tasks_; }
  nn::ObservationEncoder encoder() { return encoder_; }
  torch::Tensor bin_centres() const { return centres_; }
  torch::Tensor positions() const { return positions_; }  // [2r+1, F], TempEnc's learned positions
  // What stage 2 (eq 9) trains: every task's G_psi, plus lambda when it is learned.
  std::vector<torch::Tensor> correction_parameters();
  // Everything else: E_v, TempEnc, MLP_m, MLP_p, F_theta, phase and progress heads.
  std::vector<torch::Tensor> stage1_parameters();
  torch::Tensor lambda() const { return lambda_; }

  // TempEnc's centre-token output h_temp, eq (3): windows [N, W, F] (positions added),
  // pad [N, W] bool (true: a padding key). Computes what temporal_->forward's centre row
  // holds, but batch-first and with the last layer's queries, attention and feed-forward for
  // the centre token only (its other rows are never read): about 1.6x fewer FLOPs at the
  // default size, and a few large GEMMs instead of per-layer transposes; the attention
  // between the projections is one operator (nn/window_attention.h). Needs dropout off
  // (eval mode or dropout 0): with dropout the last layer would draw fewer random numbers.
  // The first layer's in-projection [q; k; v] of every window of a span ([C, L + 2r, F]
  // frames, with positions added: the windows forward() builds, centres at span positions
  // [r, L + r)). The projection is affine, so it is computed once per frame and once per
  // position: equal to linear(windows + positions, W_in, b_in) up to float summation order,
  // with a GEMM over C (L + 2r) frames instead of C L W tokens (L W / (L + 2r) fewer rows:
  // 13.6x for labelling's chunks of 64 centres, 11.3x for training's 32, 17x in the limit).
  struct FirstLayerProjection {
    torch::Tensor per_frame;     // [C, L + 2r, 3F]: linear(span, W_in, b_in)
    torch::Tensor per_position;  // [2r + 1, 3F]: positions W_in^T
    bool defined() const { return per_frame.defined(); }
    // The two added in window layout, [C L, W, 3F] (window l of chunk c: span frames l .. l + 2r).
    torch::Tensor windows() const;
  };
  // first, when given, is the first layer's in-projection of `windows`
  // (first_layer_projection below) and replaces that GEMM. Without a gradient to compute
  // (labelling), the first layer's attention reads it as the two parts
  // (nn::window_attention_unfolded: the same bits, without the [C L, W, 3F] tensor).
  torch::Tensor temporal_centre(const torch::Tensor& windows, const torch::Tensor& pad,
                                const FirstLayerProjection& first = {});
  FirstLayerProjection first_layer_projection(const torch::Tensor& span);
  // The same through LibTorch's TransformerEncoder, all rows of every layer: the reference
  // temporal_centre is tested against, and the path taken while training with dropout.
  torch::Tensor temporal_centre_reference(const torch::Tensor& windows, const torch::Tensor& pad);

 private:
  // The TempEnc's centre outputs [M, F] by nn::temporal_encoder_centres: frames [C, S, F] (the
  // encoder's, contiguous), outside [C, S], centre m at chunk[m], frame context + offset[m].
  torch::Tensor temporal_centre_fused(const torch::Tensor& frames, const torch::Tensor& outside, int64_t context,
                                      const torch::Tensor& chunk, const torch::Tensor& offset);
  // eq (6) on the frames' features f_t [N, F]: out's logits and cost_raw (fused: F_theta through
  // nn::fused_mlp); without the correction (the raw variant) also delta = 0 and cost_hat =
  // cost_raw. Returns whether the correction follows.
  bool base_forward(const torch::Tensor& f_t, bool fused_mlps, CriticOutput& out);
  // eq (4)'s input [f_t; f_t - f_{t-1}; f_{t+1} - f_t], a neighbour outside its episode
  // standing in as f_t itself (zero motion at the edges, whatever the padding holds).
  static torch::Tensor motion_input(const torch::Tensor& f_t, const torch::Tensor& prev, const torch::Tensor& next,
                                    const torch::Tensor& prev_outside, const torch::Tensor& next_outside);
  // eq (5) and (7) per task from h [N, hidden] and l_raw: fills out's phase_log_probs, progress,
  // delta and cost_hat (cost_raw and logits already set). head [N]: each row's task head. fused:
  // G_psi through nn::fused_mlp.
  void task_heads_forward(const torch::Tensor& h, const torch::Tensor& head, bool fused, CriticOutput& out);

  CriticConfig config_;
  std::vector<CriticTask> tasks_;
  nn::ObservationEncoder encoder_{nullptr};
  torch::Tensor positions_;  // [2r+1, F] learned positional embeddings, sinusoidal init
  torch::nn::TransformerEncoder temporal_{nullptr};
  nn::Mlp motion_{nullptr};
  nn::Mlp fuse_{nullptr};  // MLP_p
  nn::Mlp base_{nullptr};  // F_theta
  torch::nn::ModuleList heads_{nullptr};
  std::vector<TaskHeads> task_heads_;
  torch::Tensor centres_;  // [B] bin centres b_j
  torch::Tensor lambda_;   // scalar, parameter iff learn_lambda
};
TORCH_MODULE(GlcCritic);

// Two-hot categorical targets over B bins on [0,1] (the same split as CostBins::two_hot):
// [N] normalised costs -> [N, B].
torch::Tensor two_hot_targets(const torch::Tensor& cost_norm, int64_t num_bins);

}  // namespace pace

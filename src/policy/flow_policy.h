#pragma once
// The flow-matching action-chunk policy v_theta(a^tau, tau | o, g) of paper eq (11)-(12),
// and its (guided) Euler sampler, eq (15) and (17). Learning code only (includes LibTorch).
//
//   o   -> nn::ObservationEncoder (state MLP, image CNN, feature projection, instruction)
//   tau -> sinusoidal embedding
//   g   -> learned embedding of {none, positive, negative} (credit_labels.h's Condition ids)
//   [f(o); emb(tau); emb(g); a^tau flattened] -> MLP -> velocity of the whole chunk [H, A]
//
// Actions are standardised per dimension with a mean / std held in buffers, so a checkpoint
// carries them; v_theta works in the standardised space and act() maps samples back.
#include <torch/torch.h>

#include "nn/mlp.h"
#include "nn/observation_encoder.h"
#include "policy/policy_config.h"

namespace pace {

// Condition ids fed to the embedding: the values of pace::Condition.
inline constexpr int64_t kBranchNone = 0;
inline constexpr int64_t kBranchPositive = 1;
inline constexpr int64_t kBranchNegative = 2;

class FlowPolicyImpl : public torch::nn::Module {
 public:
  FlowPolicyImpl(const PolicyConfig& config, const nn::ObservationLayout& layout);

  // f(o): [N, obs_dim]. Under freeze_encoder this runs without building a graph.
  torch::Tensor encode(const nn::ObsBatch& obs);
  // v_theta(a^tau, tau | o, g): features [N, F], a_tau [N, H, A] (standardised), tau [N],
  // condition [N] int64 in {0, 1, 2} -> [N, H, A].
  torch::Tensor velocity(const torch::Tensor& features, const torch::Tensor& a_tau, const torch::Tensor& tau,
                         const torch::Tensor& condition);

  // The velocity a guidance rule prescribes, eq (15) / (17). Every branch the rule needs is
  // stacked along the batch dimension and evaluated in ONE velocity() pass.
  torch::Tensor guided_velocity(const torch::Tensor& features, const torch::Tensor& a_tau, const torch::Tensor& tau,
                                const GuidanceRule& rule);
  // Integrates da/dtau = v from a^0 = noise ([N, H, A], standardised) to tau = 1 with `steps`
  // Euler steps; returns standardised chunks. No graph is built.
  torch::Tensor sample_from_noise(const torch::Tensor& features, const torch::Tensor& noise, const GuidanceRule& rule,
                                  int steps);
  // Draws the noise from `generator` and returns chunks in action units [N, H, A].
  torch::Tensor act(const nn::ObsBatch& obs, const GuidanceRule& rule, int steps, at::Generator& generator);
  // The same from given noise [N, H, A] (standardised), e.g. one generator per row.
  torch::Tensor act_from_noise(const nn::ObsBatch& obs, const torch::Tensor& noise, const GuidanceRule& rule,
                               int steps);

  // Action standardisation (buffers). fit_action_normalization reads actions [M, A].
  void fit_action_normalization(const torch::Tensor& actions);
  torch::Tensor normalize_actions(const torch::Tensor& actions) const;    // [..., A]
  torch::Tensor denormalize_actions(const torch::Tensor& actions) const;  // [..., A]
  torch::Tensor action_mean() const { return action_mean_; }
  torch::Tensor action_std() const { return action_std_; }

  // Stops (or restarts) gradient flow into the encoder; its parameters leave the optimiser's
  // view through trainable_parameters().
  void set_encoder_frozen(bool frozen);
  bool encoder_frozen() const { return encoder_frozen_; }
  std::vector<torch::Tensor> trainable_parameters();

  nn::ObservationEncoder encoder() { return encoder_; }
  nn::Mlp head() { return head_; }
  torch::Tensor condition_table() { return condition_embedding_->weight; }  // [3, condition_embed_dim]
  // emb(tau): tau [N] -> [N, time_embed_dim], the sinusoidal embedding velocity() feeds the head.
  torch::Tensor time_embedding(const torch::Tensor& tau) const;
  const PolicyConfig& config() const { return config_; }
  int64_t chunk_len() const { return config_.chunk_len; }
  int64_t action_dim() const { return config_.action_dim; }

 private:
  // sample_from_noise's Euler steps on the fused kernels: features [n, F] and the steps' time
  // embeddings step_embedding [K, T] contiguous, the guidance rule's branches (condition ids)
  // and their weights in eq (15) / (17), a [n, H*A] contiguous, integrated in place.
  void euler_steps_fused(const torch::Tensor& features, const torch::Tensor& step_embedding,
                         const std::vector<int64_t>& branches, const std::vector<double>& branch_weights, double dt,
                         torch::Tensor& a);

  PolicyConfig config_;
  bool encoder_frozen_ = false;
  nn::ObservationEncoder encoder_{nullptr};
  torch::nn::Embedding condition_embedding_{nullptr};
  nn::Mlp head_{nullptr};
  torch::Tensor action_mean_, action_std_;
};
TORCH_MODULE(FlowPolicy);

// Encoder options of a policy config over a layout.
nn::ObservationEncoderOptions policy_encoder_options(const PolicyConfig& config, const nn::ObservationLayout& layout);

}  // namespace pace

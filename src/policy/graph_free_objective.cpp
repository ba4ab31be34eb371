#include "policy/graph_free_objective.h"

#include <algorithm>

#include "core/error.h"
#include "nn/fused_mlp.h"
#include "nn/gather_rows.h"
#include "nn/mlp_kernel.h"
#include "nn/train_step.h"
#include "policy/flow_matching_kernel.h"

namespace pace {

bool graph_free_supported(FlowPolicy& policy) {
  return policy->config().fused_kernels && policy->head()->plain() && policy->encoder()->supports_graph_free();
}

namespace {

// The step's buffers, one set per thread (each shard thread has its own), kept between steps.
struct Workspace {
  nn::EncoderTape encoder;
  nn::MlpTape head;
  std::vector<float> input, actions, mask, v, diff, scale, grad_v, grad_features_rows, grad_condition_rows,
      grad_features;
};

}  // namespace

GraphFreeLoss graph_free_objective_gradient(FlowPolicy& policy, const PolicyBatch& batch, const DrawnTerms& terms) {
  if (!graph_free_supported(policy)) throw Error("the graph-free policy gradient does not support this architecture");
  torch::NoGradGuard no_grad;
  thread_local Workspace w;
  const PolicyConfig& config = policy->config();
  const bool train_encoder = !policy->encoder_frozen();
  nn::Mlp head = policy->head();
  const std::vector<torch::Tensor> weights = head->weights(), biases = head->biases();
  const torch::Tensor table = policy->condition_table();
  const int64_t M = terms.rows.numel();
  GraphFreeLoss out;
  out.terms = torch::empty({M});
  if (M == 0) {
    // No term of the batch here: a zero gradient, as a loss without parameters leaves it.
    for (const auto& p : policy->trainable_parameters()) {
      float* g = nn::gradient_to_write(p);
      std::fill(g, g + p.numel(), 0.0f);
    }
    return out;
  }
  const int64_t H = config.chunk_len, A = config.action_dim, chunk = H * A;
  const int64_t F = config.obs_dim, T = config.time_embed_dim, G = config.condition_embed_dim;
  const int64_t in = weights[0].size(1);
  if (in != F + T + G + chunk) throw Error("the policy head's input is not [f(o); emb(tau); emb(g); a]");

  // f(o) of every row of the batch.
  policy->encoder()->forward_graph_free(batch.obs, train_encoder, w.encoder);
  const int64_t N = w.encoder.rows;

  // The head's input [M, in], velocity()'s [f(o); emb(tau); emb(g); a^tau] for each term.
  const torch::Tensor rows_t = terms.rows.contiguous(), cond_t = terms.cond.to(torch::kInt64).contiguous();
  const int64_t *rows = rows_t.data_ptr<int64_t>(), *cond = cond_t.data_ptr<int64_t>();
  for (int64_t i = 0; i < M; ++i) {
    if (rows[i] < 0 || rows[i] >= N) throw Error("a policy term's row lies outside its batch");
    if (cond[i] < 0 || cond[i] >= table.size(0))
      throw Error("a policy term's condition is not none, positive or negative");
  }
  const torch::Tensor time = policy->time_embedding(terms.tau).contiguous();
  const torch::Tensor actions_t = batch.actions.to(torch::kFloat32).contiguous();
  const torch::Tensor mask_t = batch.mask.to(torch::kFloat32).contiguous();
  if (actions_t.numel() != N * chunk || mask_t.numel() != N * H)
    throw Error("the policy batch's action chunks or mask do not match its " + std::to_string(N) + " rows");
  const torch::Tensor eps_t = terms.eps.contiguous(), tau_t = terms.tau.to(torch::kFloat32).contiguous();
  if (eps_t.numel() != M * chunk || tau_t.numel() != M || terms.weight.numel() != M)
    throw Error("the policy terms' noise, times or weights do not match their " + std::to_string(M) + " rows");
  const torch::Tensor weight_t = terms.weight.to(torch::kFloat32).contiguous();
  w.input.resize(static_cast<size_t>(M * in));
  w.actions.resize(static_cast<size_t>(M * chunk));
  w.mask.resize(static_cast<size_t>(M * H));
  const float *features = w.encoder.features.data(), *pt = time.data_ptr<float>(), *pg = table.data_ptr<float>();
  const float *pa = actions_t.data_ptr<float>(), *pm = mask_t.data_ptr<float>();
  for (int64_t i = 0; i < M; ++i) {
    float* x = w.input.data() + i * in;
    std::copy(features + rows[i] * F, features + (rows[i] + 1) * F, x);
    std::copy(pt + i * T, pt + (i + 1) * T, x + F);
    std::copy(pg + cond[i] * G, pg + (cond[i] + 1) * G, x + F + T);
    std::copy(pa + rows[i] * chunk, pa + (rows[i] + 1) * chunk, w.actions.data() + i * chunk);
    std::copy(pm + rows[i] * H, pm + (rows[i] + 1) * H, w.mask.data() + i * H);
  }
  interpolate_noise_and_data(w.actions.data(), eps_t.data_ptr<float>(), tau_t.data_ptr<float>(), M, chunk,
                             w.input.data() + F + T + G, in);  // eq (11)

  // The head, forward.
  const std::vector<nn::DenseLayer> layers = nn::dense_layers(weights, biases);
  w.v.resize(static_cast<size_t>(M * chunk));
  w.head.forward(w.input.data(), M, layers, true, w.v.data());

  // eq (12) and its gradient.
  w.diff.resize(static_cast<size_t>(M * chunk));
  w.scale.resize(static_cast<size_t>(M));
  w.grad_v.resize(static_cast<size_t>(M * chunk));
  const double loss = flow_matching_loss_forward(w.v.data(), w.actions.data(), eps_t.data_ptr<float>(), w.mask.data(),
                                                 weight_t.data_ptr<float>(), M, H, A, w.diff.data(), w.scale.data(),
                                                 out.terms.data_ptr<float>());
  out.loss = static_cast<float>(loss);
  flow_matching_loss_backward(1.0f, w.diff.data(), w.scale.data(), w.mask.data(), M, H, A, w.grad_v.data());

  // The head, backward: its weights and biases, and the input's f(o) and emb(g) columns (emb(tau)
  // and a^tau need none).
  std::vector<nn::InputGradBlock> grad_input;
  w.grad_condition_rows.resize(static_cast<size_t>(M * G));
  if (train_encoder) {
    w.grad_features_rows.resize(static_cast<size_t>(M * F));
    grad_input.push_back({w.grad_features_rows.data(), 0, F});
  }
  grad_input.push_back({w.grad_condition_rows.data(), F + T, G});
  std::vector<float*> grad_w, grad_b;
  for (size_t l = 0; l < layers.size(); ++l) {
    grad_w.push_back(nn::gradient_to_write(weights[l]));
    grad_b.push_back(nn::gradient_to_write(biases[l]));
  }
  w.head.backward(w.input.data(), M, layers, w.grad_v.data(), grad_input, grad_w, grad_b);

  // The lookups' gradients: each term's rows added to its table row, in term order.
  float* grad_table = nn::gradient_to_write(table);
  std::fill(grad_table, grad_table + table.numel(), 0.0f);
  nn::add_rows_at(w.grad_condition_rows.data(), cond, M, G, grad_table);
  if (train_encoder) {
    w.grad_features.assign(static_cast<size_t>(N * F), 0.0f);
    nn::add_rows_at(w.grad_features_rows.data(), rows, M, F, w.grad_features.data());
    policy->encoder()->backward_graph_free(w.encoder, w.grad_features.data());
  }
  return out;
}

}  // namespace pace

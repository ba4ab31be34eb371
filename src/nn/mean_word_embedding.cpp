#include "nn/mean_word_embedding.h"

#include <algorithm>
#include <string>

#include "core/error.h"

namespace pace::nn {

namespace {

// The number of present words of each row (at least 1: an instruction of padding alone has
// mean 0, as the reference's clamp_min(1) gives).
std::vector<float> word_counts(const int64_t* ids, int64_t N, int64_t L) {
  std::vector<float> counts(static_cast<size_t>(N), 0.0f);
  for (int64_t n = 0; n < N; ++n) {
    int64_t present = 0;
    for (int64_t l = 0; l < L; ++l) present += ids[n * L + l] > 0 ? 1 : 0;
    counts[static_cast<size_t>(n)] = static_cast<float>(std::max<int64_t>(present, 1));
  }
  return counts;
}

class MeanWordEmbeddingFunction : public torch::autograd::Function<MeanWordEmbeddingFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& table_in,
                               const torch::Tensor& ids_in) {
    const torch::Tensor table = table_in.contiguous(), ids = ids_in.contiguous();
    const int64_t V = table.size(0), D = table.size(1), N = ids.size(0), L = ids.size(1);
    torch::Tensor out = torch::empty({N, D}, table.options());
    mean_word_embedding_forward(table.data_ptr<float>(), V, D, ids.data_ptr<int64_t>(), N, L, out.data_ptr<float>(), D);
    if (ctx) {
      ctx->save_for_backward({ids});
      ctx->saved_data["rows"] = V;
    }
    return out;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grad_outputs) {
    if (torch::GradMode::is_enabled()) throw Error("mean_word_embedding has no second derivative (create_graph)");
    const torch::Tensor ids = ctx->get_saved_variables()[0];
    const int64_t V = ctx->saved_data["rows"].toInt();
    const torch::Tensor grad = grad_outputs[0].contiguous();
    torch::Tensor grad_table = torch::zeros({V, grad.size(1)}, grad.options());
    mean_word_embedding_add_gradient(grad.data_ptr<float>(), grad.size(1), ids.data_ptr<int64_t>(), ids.size(0),
                                     ids.size(1), grad.size(1), grad_table.data_ptr<float>());
    return {grad_table, torch::Tensor()};
  }
};

}  // namespace

void mean_word_embedding_forward(const float* table, int64_t V, int64_t D, const int64_t* id, int64_t N, int64_t L,
                                 float* out, int64_t ld_out) {
  for (int64_t i = 0; i < N * L; ++i) {
    if (id[i] < 0 || id[i] >= V)
      throw Error("mean_word_embedding: word id " + std::to_string(id[i]) + " outside a table of " + std::to_string(V) +
                  " rows");
  }
  const std::vector<float> counts = word_counts(id, N, L);
  // The sum in LibTorch 1.13's order for a reduction over the middle dimension of one vector's
  // lanes: word l into accumulator l % 4, the four added left to right ((a0 + a1) + a2) + a3
  // (measured equal bit for bit 8 and 16 wide up to 16 words, the shipped sizes; at other
  // sizes it groups lanes and rows otherwise, and this is within a float sum's rounding of it). A padding word adds 0
  // there, nothing here: the same sum.
  std::vector<float> acc(static_cast<size_t>(4 * D));
  for (int64_t n = 0; n < N; ++n) {
    std::fill(acc.begin(), acc.end(), 0.0f);
    for (int64_t l = 0; l < L; ++l) {
      if (id[n * L + l] <= 0) continue;
      const float* word = table + id[n * L + l] * D;
      float* a = acc.data() + (l % 4) * D;
      for (int64_t d = 0; d < D; ++d) a[d] += word[d];
    }
    const float count = counts[static_cast<size_t>(n)];
    float* row = out + n * ld_out;
    for (int64_t d = 0; d < D; ++d) row[d] = (((acc[d] + acc[D + d]) + acc[2 * D + d]) + acc[3 * D + d]) / count;
  }
}

void mean_word_embedding_add_gradient(const float* g, int64_t ld_grad, const int64_t* id, int64_t N, int64_t L,
                                      int64_t D, float* grad_table) {
  const std::vector<float> counts = word_counts(id, N, L);
  std::vector<float> scaled(static_cast<size_t>(D));
  for (int64_t n = 0; n < N; ++n) {
    // d out_n / d table[id] = 1 / count for each present word.
    const float count = counts[static_cast<size_t>(n)];
    for (int64_t d = 0; d < D; ++d) scaled[static_cast<size_t>(d)] = g[n * ld_grad + d] / count;
    for (int64_t l = 0; l < L; ++l) {
      if (id[n * L + l] <= 0) continue;
      float* row = grad_table + id[n * L + l] * D;
      for (int64_t d = 0; d < D; ++d) row[d] += scaled[static_cast<size_t>(d)];
    }
  }
}

torch::Tensor mean_word_embedding(const torch::Tensor& table, const torch::Tensor& ids) {
  if (table.dim() != 2 || table.scalar_type() != torch::kFloat32 || !table.device().is_cpu())
    throw Error("mean_word_embedding: the table must be a [V, D] float CPU tensor");
  if (ids.dim() != 2 || ids.scalar_type() != torch::kInt64)
    throw Error("mean_word_embedding: the ids must be [N, L] int64");
  if (!(torch::GradMode::is_enabled() && table.requires_grad())) {
    torch::NoGradGuard no_grad;
    return MeanWordEmbeddingFunction::forward(nullptr, table, ids);
  }
  return MeanWordEmbeddingFunction::apply(table, ids);
}

}  // namespace pace::nn

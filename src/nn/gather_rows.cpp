#include "nn/gather_rows.h"

#include <algorithm>
#include <string>

#include "core/error.h"

namespace pace::nn {

namespace {

class GatherRowsFunction : public torch::autograd::Function<GatherRowsFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& table_in,
                               const torch::Tensor& index_in) {
    const torch::Tensor table = table_in.contiguous(), index = index_in.contiguous();
    const int64_t R = table.size(0), C = table.size(1), N = index.size(0);
    const int64_t* idx = index.data_ptr<int64_t>();
    for (int64_t i = 0; i < N; ++i) {
      if (idx[i] < 0 || idx[i] >= R)
        throw Error("gather_rows: index " + std::to_string(idx[i]) + " outside a table of " + std::to_string(R) + " rows");
    }
    torch::Tensor out = torch::empty({N, C}, table.options());
    const float* src = table.data_ptr<float>();
    float* dst = out.data_ptr<float>();
    for (int64_t i = 0; i < N; ++i) std::copy(src + idx[i] * C, src + (idx[i] + 1) * C, dst + i * C);
    if (ctx) {
      ctx->save_for_backward({index});
      ctx->saved_data["rows"] = R;
    }
    return out;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grad_outputs) {
    if (torch::GradMode::is_enabled()) throw Error("gather_rows has no second derivative (create_graph)");
    const torch::Tensor index = ctx->get_saved_variables()[0];
    const int64_t R = ctx->saved_data["rows"].toInt();
    const torch::Tensor grad = grad_outputs[0].contiguous();
    const int64_t N = index.size(0), C = grad.size(1);
    torch::Tensor grad_table = torch::zeros({R, C}, grad.options());
    add_rows_at(grad.data_ptr<float>(), index.data_ptr<int64_t>(), N, C, grad_table.data_ptr<float>());
    return {grad_table, torch::Tensor()};
  }
};

}  // namespace

void add_rows_at(const float* grad, const int64_t* index, int64_t n, int64_t cols, float* table) {
  for (int64_t i = 0; i < n; ++i) {
    float* row = table + index[i] * cols;
    const float* gi = grad + i * cols;
    for (int64_t c = 0; c < cols; ++c) row[c] += gi[c];
  }
}

torch::Tensor gather_rows(const torch::Tensor& table, const torch::Tensor& index) {
  if (table.dim() != 2 || table.scalar_type() != torch::kFloat32 || !table.device().is_cpu())
    throw Error("gather_rows: the table must be a [R, C] float CPU tensor");
  if (index.dim() != 1 || index.scalar_type() != torch::kInt64) throw Error("gather_rows: the index must be [N] int64");
  if (!(torch::GradMode::is_enabled() && table.requires_grad())) {
    torch::NoGradGuard no_grad;
    return GatherRowsFunction::forward(nullptr, table, index);
  }
  return GatherRowsFunction::apply(table, index);
}

}  // namespace pace::nn

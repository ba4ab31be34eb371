#include "nn/fused_adamw.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "nn/adamw_kernel.h"
#include "nn/data_parallel_shards.h"

namespace pace::nn {

namespace {

void check_float_contiguous(const torch::Tensor& t, const char* what) {
  if (t.scalar_type() != torch::kFloat32 || !t.is_contiguous() || !t.device().is_cpu()) {
    throw Error(std::string("FusedAdamW needs contiguous float32 CPU tensors; a ") + what + " is " +
                std::string(c10::toString(t.scalar_type())) + (t.is_contiguous() ? "" : ", not contiguous"));
  }
}

// The tensors' elements laid end to end (sizes[i] elements for tensor i) and cut into one
// contiguous range per shard of `threads` (one range without): body(shard, i, begin, end) for
// each piece [begin, end) of tensor i in shard `shard`'s range, on that shard's thread.
template <class Body>
void for_each_piece(const std::vector<int64_t>& sizes, ShardThreads* threads, const Body& body) {
  int64_t total = 0;
  for (int64_t n : sizes) total += n;
  auto run_range = [&](int shard, int64_t begin, int64_t end) {
    int64_t offset = 0;
    for (size_t i = 0; i < sizes.size() && offset < end; ++i) {
      const int64_t lo = std::max(begin, offset), hi = std::min(end, offset + sizes[i]);
      if (lo < hi) body(shard, i, lo - offset, hi - offset);
      offset += sizes[i];
    }
  };
  if (!threads || threads->shards() == 1) {
    run_range(0, 0, total);
    return;
  }
  threads->run([&](int s) {
    const auto [begin, end] = shard_bounds(total, s, threads->shards());
    run_range(s, begin, end);
  });
}

}  // namespace

FusedAdamW::FusedAdamW(std::vector<torch::optim::OptimizerParamGroup> groups, torch::optim::AdamWOptions defaults)
    : torch::optim::Optimizer(std::move(groups), std::make_unique<torch::optim::AdamWOptions>(defaults)) {
  for (const auto& group : param_groups()) {
    const auto& o = static_cast<const torch::optim::AdamWOptions&>(group.options());
    if (o.amsgrad()) throw Error("FusedAdamW does not implement amsgrad");
  }
}

FusedAdamW::FusedAdamW(std::vector<torch::Tensor> parameters, torch::optim::AdamWOptions defaults)
    : FusedAdamW(std::vector<torch::optim::OptimizerParamGroup>{torch::optim::OptimizerParamGroup(std::move(parameters))},
                 defaults) {}

torch::Tensor FusedAdamW::step(LossClosure closure) {
  torch::Tensor loss;
  if (closure) {
    torch::AutoGradMode enable(true);
    loss = closure();
  }
  torch::NoGradGuard no_grad;
  struct Piece {
    float *p, *m, *v;
    const float* g;
    AdamWStepScalars s;
  };
  std::vector<Piece> pieces;
  std::vector<int64_t> sizes;
  std::vector<c10::TensorImpl*> updated;  // the parameters the passes write
  std::vector<torch::Tensor> contiguous_grads;  // alive until the passes are done
  for (auto& group : param_groups()) {
    const auto& o = static_cast<const torch::optim::AdamWOptions&>(group.options());
    const double beta1 = std::get<0>(o.betas()), beta2 = std::get<1>(o.betas());
    for (auto& p : group.params()) {
      if (!p.grad().defined()) continue;  // as torch::optim::AdamW: no gradient, no update
      check_float_contiguous(p, "parameter");
      torch::Tensor g = p.grad();
      if (!g.is_contiguous()) {
        contiguous_grads.push_back(g.contiguous());
        g = contiguous_grads.back();
      }
      check_float_contiguous(g, "gradient");
      State& st = states_[p.unsafeGetTensorImpl()];
      if (!st.exp_avg.defined()) {
        st.exp_avg = torch::zeros_like(p, torch::MemoryFormat::Contiguous);
        st.exp_avg_sq = torch::zeros_like(p, torch::MemoryFormat::Contiguous);
      }
      ++st.step;
      const double bias_correction1 = 1.0 - std::pow(beta1, static_cast<double>(st.step));
      const double bias_correction2 = 1.0 - std::pow(beta2, static_cast<double>(st.step));
      AdamWStepScalars s;
      s.decay = static_cast<float>(1.0 - o.lr() * o.weight_decay());
      s.beta1 = static_cast<float>(beta1);
      s.one_minus_beta1 = static_cast<float>(1.0 - beta1);
      s.beta2 = static_cast<float>(beta2);
      s.one_minus_beta2 = static_cast<float>(1.0 - beta2);
      s.sqrt_bias_correction2 = static_cast<float>(std::sqrt(bias_correction2));
      s.eps = static_cast<float>(o.eps());
      s.neg_step_size = static_cast<float>(-o.lr() / bias_correction1);
      pieces.push_back({p.data_ptr<float>(), st.exp_avg.data_ptr<float>(), st.exp_avg_sq.data_ptr<float>(),
                        g.data_ptr<float>(), s});
      sizes.push_back(p.numel());
      updated.push_back(p.unsafeGetTensorImpl());
    }
  }
  for_each_piece(sizes, threads_, [&](int, size_t i, int64_t begin, int64_t end) {
    const Piece& q = pieces[i];
    adamw_update(q.p + begin, q.g + begin, q.m + begin, q.v + begin, end - begin, q.s);
  });
  // The parameters changed through raw pointers: bump their version counters, as LibTorch's
  // in-place operators do, so that a graph that saved one before this step refuses to
  // backward through it instead of reading the new values.
  for (c10::TensorImpl* impl : updated) impl->bump_version();
  return loss;
}

double clip_grad_norm(const std::vector<torch::Tensor>& parameters, double max_norm, ShardThreads* threads) {
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> grads;
  for (const auto& p : parameters) {
    if (p.grad().defined()) grads.push_back(p.grad());
  }
  if (grads.empty()) return 0.0;
  // Gradients the fused passes cannot read in place take LibTorch's own operators.
  std::vector<torch::Tensor> fused, other;
  for (auto& g : grads) {
    (g.scalar_type() == torch::kFloat32 && g.is_contiguous() && g.device().is_cpu() ? fused : other).push_back(g);
  }
  std::vector<int64_t> sizes;
  for (const auto& g : fused) sizes.push_back(g.numel());
  // Each shard sums its own range; the partial sums are added in shard order.
  std::vector<double> partial(static_cast<size_t>(threads ? threads->shards() : 1), 0.0);
  for_each_piece(sizes, threads, [&](int shard, size_t i, int64_t begin, int64_t end) {
    partial[static_cast<size_t>(shard)] += sum_of_squares(fused[i].data_ptr<float>() + begin, end - begin);
  });
  double squares = 0.0;
  for (double v : partial) squares += v;
  for (const auto& g : other) squares += g.to(torch::kFloat64).pow(2).sum().item<double>();
  const double norm = std::sqrt(squares);
  const double coefficient = max_norm / (norm + 1e-6);
  if (coefficient < 1.0) {
    const float factor = static_cast<float>(coefficient);
    for_each_piece(sizes, threads, [&](int, size_t i, int64_t begin, int64_t end) {
      scale_in_place(fused[i].data_ptr<float>() + begin, end - begin, factor);
    });
    for (auto& g : other) g.mul_(coefficient);
  }
  return norm;
}

}  // namespace pace::nn

#include "dist/tensor_collectives.h"

#include <algorithm>
#include <chrono>

#include "dist/gloo_group.h"

namespace pace::dist {

namespace {

// Groups consecutive float32 tensors into buckets of at most `bucket_bytes` (a tensor larger
// than a bucket gets one of its own) and hands each bucket, flattened, to `collective`, then
// copies the result back into the tensors. A tensor of another type (an integer buffer) goes
// alone in its own type, so that no value is rounded through float32.
template <class Collective>
void bucketed(const std::vector<torch::Tensor>& tensors, int64_t bucket_bytes, Collective collective) {
  const int64_t max_elements = std::max<int64_t>(1, bucket_bytes / static_cast<int64_t>(sizeof(float)));
  auto is_float = [&](size_t i) { return tensors[i].scalar_type() == torch::kFloat32; };
  torch::NoGradGuard no_grad;
  size_t first = 0;
  while (first < tensors.size()) {
    size_t last = first + 1;
    int64_t elements = tensors[first].numel();
    if (is_float(first)) {
      while (last < tensors.size() && is_float(last) && elements + tensors[last].numel() <= max_elements) {
        elements += tensors[last].numel();
        ++last;
      }
    }
    std::vector<torch::Tensor> flat_parts;
    for (size_t i = first; i < last; ++i) flat_parts.push_back(tensors[i].detach().reshape({-1}));
    torch::Tensor bucket = torch::cat(flat_parts);  // a copy: the collective works in place on it
    collective(bucket);
    int64_t offset = 0;
    for (size_t i = first; i < last; ++i) {
      const int64_t n = tensors[i].numel();
      tensors[i].copy_(bucket.narrow(0, offset, n).view(tensors[i].sizes()));
      offset += n;
    }
    first = last;
  }
}

}  // namespace

void all_reduce_sum(ProcessGroup& group, const std::vector<torch::Tensor>& tensors, const std::string& what,
                    int64_t bucket_bytes) {
  ProcessGroup::Impl& impl = group.impl();
  bucketed(tensors, bucket_bytes, [&](torch::Tensor& bucket) {
    std::vector<at::Tensor> one{bucket};
    impl.run(what, [&] { return impl.gloo->allreduce(one); });
  });
}

void broadcast(ProcessGroup& group, const std::vector<torch::Tensor>& tensors, int root, const std::string& what,
               int64_t bucket_bytes) {
  ProcessGroup::Impl& impl = group.impl();
  c10d::BroadcastOptions options;
  options.rootRank = root;
  bucketed(tensors, bucket_bytes, [&](torch::Tensor& bucket) {
    std::vector<at::Tensor> one{bucket};
    impl.run(what, [&] { return impl.gloo->broadcast(one, options); });
  });
}

void GradientAllReduce::operator()(const std::vector<torch::Tensor>& parameters) {
  const auto start = std::chrono::steady_clock::now();
  // One flag per parameter travels with the gradients: summed, it says whether any rank has a
  // gradient for it, so that a parameter no rank touched stays without one (as in one process).
  std::vector<float> flags(parameters.size(), 0.0f);
  std::vector<torch::Tensor> grads{torch::Tensor()};
  for (size_t i = 0; i < parameters.size(); ++i) {
    const torch::Tensor& g = parameters[i].grad();
    flags[i] = g.defined() ? 1.0f : 0.0f;
    grads.push_back(g.defined() ? g : torch::zeros_like(parameters[i]));
  }
  grads[0] = torch::tensor(flags, torch::kFloat32);
  all_reduce_sum(*group_, grads, "the gradient all-reduce", bucket_bytes_);
  const float* any_rank = grads[0].data_ptr<float>();
  for (size_t i = 0; i < parameters.size(); ++i) {
    torch::Tensor p = parameters[i];
    if (any_rank[i] != 0.0f && !p.grad().defined()) p.mutable_grad() = grads[i + 1];
  }
  total_s_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ++calls_;
}

}  // namespace pace::dist

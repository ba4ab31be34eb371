#include "policy/sharded_objective.h"

#include <limits>

namespace pace {

ObjectiveLoss sharded_objective_gradient(nn::ShardThreads& threads, nn::ShardReplicas<FlowPolicy>& replicas,
                                         const PolicyChunks& chunks, const torch::Tensor& frames,
                                         int64_t unconditional_only, PolicyObjective objective, const PolicyConfig& config,
                                         at::Generator& generator) {
  const int shards = threads.shards();
  std::vector<at::Generator> copies;
  for (int s = 1; s < shards; ++s) copies.push_back(generator.clone());
  std::vector<ObjectiveLoss> parts(static_cast<size_t>(shards));
  std::vector<double> values(static_cast<size_t>(shards), 0.0);
  replicas.run_shards(threads, [&](int s) {
    const auto [begin, end] = nn::shard_bounds(frames.size(0), s, shards);
    BatchShard shard = chunks.shard(frames, begin, end);
    shard.unconditional_only = unconditional_only;
    FlowPolicy& model = replicas.module(s);
    PolicyBatch batch = chunks.batch(frames.slice(0, begin, end));
    batch.actions = model->normalize_actions(batch.actions);
    at::Generator& g = s == 0 ? generator : copies[static_cast<size_t>(s - 1)];
    ObjectiveLoss& part = parts[static_cast<size_t>(s)];
    part = objective_gradient(model, objective, batch, config, g, &shard);
    values[static_cast<size_t>(s)] = part.loss.item<double>();
    part.loss = torch::Tensor();  // on the autograd path the shard's graph is freed on its own thread
  }, nn::ShardReplicas<FlowPolicy>::BodyGradients::kWritten);
  ObjectiveLoss out;
  double total = 0.0;
  for (int s = 0; s < shards; ++s) {
    const ObjectiveLoss& part = parts[static_cast<size_t>(s)];
    total += values[static_cast<size_t>(s)];
    out.unconditional_sum += part.unconditional_sum;
    out.conditional_sum += part.conditional_sum;
    out.unconditional_terms += part.unconditional_terms;
    out.conditional_terms += part.conditional_terms;
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  out.loss = torch::tensor(total, torch::kFloat64);
  out.unconditional =
      out.unconditional_terms > 0 ? out.unconditional_sum / static_cast<double>(out.unconditional_terms) : nan;
  out.conditional = out.conditional_terms > 0 ? out.conditional_sum / static_cast<double>(out.conditional_terms) : nan;
  return out;
}

}  // namespace pace

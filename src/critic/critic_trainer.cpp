#include "critic/critic_trainer.h"

#include <array>
#include <cmath>
#include <cstdio>
#include <limits>

#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"

namespace pace {

namespace {

torch::Tensor masked_mean_or_zero(const torch::Tensor& values) {
  return values.numel() > 0 ? values.mean() : torch::zeros({}, values.options());
}

// Parameters and buffers, cloned: the best epoch's state for early stopping.
std::vector<torch::Tensor> snapshot(torch::nn::Module& module) {
  std::vector<torch::Tensor> state;
  for (auto& p : module.parameters()) state.push_back(p.detach().clone());
  for (auto& b : module.buffers()) state.push_back(b.detach().clone());
  return state;
}

void restore(torch::nn::Module& module, const std::vector<torch::Tensor>& state) {
  torch::NoGradGuard no_grad;
  size_t i = 0;
  for (auto& p : module.parameters()) p.copy_(state[i++]);
  for (auto& b : module.buffers()) b.copy_(state[i++]);
}

}  // namespace

GlobalFrameCounts local_frame_counts(const CriticBatch& batch) {
  GlobalFrameCounts c;
  c.valid = batch.valid.sum().item<double>();
  c.phase_known = batch.valid.logical_and(batch.phase >= 0).sum().item<double>();
  c.progress_known = batch.valid.logical_and(torch::isfinite(batch.progress)).sum().item<double>();
  return c;
}

namespace {
// The mean of `values` over this batch, or with `count` (the global batch's count) its share.
torch::Tensor mean_or_share(const torch::Tensor& values, const double* count) {
  if (!count) return values.mean();
  return *count > 0.0 ? values.sum() / *count : values.sum() * 0.0;
}
}  // namespace

Stage1Losses stage1_losses(const CriticOutput& out, const CriticBatch& batch, const CriticConfig& config,
                           const GlobalFrameCounts* global) {
  Stage1Losses l;
  // Rows are selected rather than weighted so that padding centres can never leak a NaN.
  torch::Tensor valid = batch.valid.nonzero().squeeze(1);
  torch::Tensor target = two_hot_targets(batch.cost_norm.index_select(0, valid), config.num_bins);
  torch::Tensor log_p = torch::log_softmax(out.logits.index_select(0, valid), 1);
  // eq (8) L_cost: categorical CE vs two-hot
  l.cost = mean_or_share(-(target * log_p).sum(1), global ? &global->valid : nullptr);
  l.total = l.cost;
  l.phase = torch::zeros({}, l.cost.options());
  l.progress = torch::zeros({}, l.cost.options());
  if (out.phase_log_probs.defined()) {
    torch::Tensor known = batch.valid.logical_and(batch.phase >= 0).nonzero().squeeze(1);
    if (known.numel() > 0) {
      if (!global) {
        l.phase = torch::nll_loss(out.phase_log_probs.index_select(0, known), batch.phase.index_select(0, known));
      } else {
        l.phase = torch::nll_loss(out.phase_log_probs.index_select(0, known), batch.phase.index_select(0, known), {},
                                  at::Reduction::Sum) /
                  global->phase_known;
      }
    }
    l.total = l.total + config.alpha_z * l.phase;  // eq (8) alpha_z L_phase
  }
  if (out.progress.defined()) {
    torch::Tensor known = batch.valid.logical_and(torch::isfinite(batch.progress)).nonzero().squeeze(1);
    if (known.numel() > 0) {
      if (!global) {
        l.progress = torch::smooth_l1_loss(out.progress.index_select(0, known), batch.progress.index_select(0, known));
      } else {
        l.progress = torch::smooth_l1_loss(out.progress.index_select(0, known), batch.progress.index_select(0, known),
                                           at::Reduction::Sum) /
                     global->progress_known;
      }
    }
    l.total = l.total + config.alpha_p * l.progress;  // eq (8) alpha_p L_progress
  }
  return l;
}

torch::Tensor stage2_loss(const CriticOutput& out, const CriticBatch& batch, const GlobalFrameCounts* global) {
  torch::Tensor valid = batch.valid.nonzero().squeeze(1);
  // eq (9): (C_hat - C)^2 against the normalised target.
  torch::Tensor sq = (out.cost_hat.index_select(0, valid) - batch.cost_norm.index_select(0, valid)).pow(2);
  if (!global) return masked_mean_or_zero(sq);
  return global->valid > 0.0 ? sq.sum() / global->valid : sq.sum() * 0.0;
}

CriticTrainer::CriticTrainer(GlcCritic model, const CriticFrames& frames, std::vector<int64_t> train_episodes,
                             std::vector<int64_t> valid_episodes, const CriticConfig& config, dist::ProcessGroup* group)
    : model_(std::move(model)),
      frames_(frames),
      train_(std::move(train_episodes)),
      valid_(std::move(valid_episodes)),
      config_(config),
      rng_(Rng(static_cast<uint64_t>(config.seed)).split(2)),
      group_(group) {
  if (train_.empty()) throw Error("no training episodes for the critic");
  if (group_) {
    // As DDP does: every rank starts from rank 0's weights and normalisation.
    std::vector<torch::Tensor> state = model_->parameters();
    for (auto& b : model_->buffers()) state.push_back(b);
    dist::broadcast(*group_, state, 0, "the critic's initial weights");
    all_reduce_ = std::make_unique<dist::GradientAllReduce>(*group_);
    gradient_hook_ = all_reduce_->hook();
  }
  optimizer_ = std::make_unique<nn::FusedAdamW>(
      model_->stage1_parameters(), torch::optim::AdamWOptions(config_.lr).weight_decay(config_.weight_decay));
  if (!group_ && config_.threads > 1) {
    shard_threads_ = std::make_unique<nn::ShardThreads>(config_.threads);
    const CriticConfig model_config = model_->config();
    const nn::ObservationLayout layout = model_->encoder()->options().layout;
    const std::vector<CriticTask> tasks = model_->tasks();
    replicas_ = std::make_unique<nn::ShardReplicas<GlcCritic>>(model_, config_.threads,
                                                               [&] { return GlcCritic(model_config, layout, tasks); });
    optimizer_->set_threads(shard_threads_.get());
  }
}

double CriticTrainer::sharded_gradient(int stage, const CriticBatch& batch) {
  const int shards = shard_threads_->shards();
  // Each shard's loss is its share of the whole batch's means, so the shares' gradients sum
  // to the batch's gradient.
  const GlobalFrameCounts global = local_frame_counts(batch);
  std::vector<double> losses(static_cast<size_t>(shards), 0.0);
  replicas_->run_shards(*shard_threads_, [&](int s) {
    const auto [begin, end] = nn::shard_bounds(batch.input.chunks, s, shards);
    if (begin == end) return;
    const CriticBatch part = slice_chunks(batch, begin, end);
    GlcCritic& model = replicas_->module(s);
    const CriticOutput out = model->forward(part.input);
    torch::Tensor loss =
        stage == 1 ? stage1_losses(out, part, config_, &global).total : stage2_loss(out, part, &global);
    loss.backward();
    losses[static_cast<size_t>(s)] = loss.item<double>();
  });
  double total = 0.0;
  for (double l : losses) total += l;
  return total;
}

void CriticTrainer::check_finite(double loss, int stage, const char* where) const {
  if (!std::isfinite(loss)) {
    throw Error("non-finite loss in critic training (stage " + std::to_string(stage) + ", epoch " +
                    std::to_string(epoch_) + ", " + where + "); nothing was written",
                {"", "", "loss"});
  }
}

double CriticTrainer::stage1_step(const CriticBatch& batch) {
  model_->train();
  const nn::TrainStep step{optimizer_.get(), model_->stage1_parameters(), config_.grad_clip, gradient_hook_};
  double loss = 0.0;
  if (sharded(1)) {
    loss = step.with_gradient([&] { return sharded_gradient(1, batch); });
  } else {
    loss = step([&] { return stage1_losses(model_->forward(batch.input), batch, config_, shard_counts_).total; });
  }
  if (!shard_counts_) check_finite(loss, 1, "training step");
  return loss;
}

void CriticTrainer::begin_stage2() {
  stage_ = 2;
  // eq (9): base, phase, progress and backbone frozen; only G_psi (and lambda) learn.
  for (auto& p : model_->stage1_parameters()) p.set_requires_grad(false);
  std::vector<torch::Tensor> correction, lambda;
  for (auto& p : model_->correction_parameters()) {
    p.set_requires_grad(true);
    (p.unsafeGetTensorImpl() == model_->lambda().unsafeGetTensorImpl() ? lambda : correction).push_back(p);
  }
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(correction,
                      std::make_unique<torch::optim::AdamWOptions>(
                          torch::optim::AdamWOptions(config_.stage2_lr).weight_decay(config_.weight_decay)));
  if (!lambda.empty()) {
    // lambda is a scale, not a weight: no decay toward 0.
    groups.emplace_back(lambda, std::make_unique<torch::optim::AdamWOptions>(
                                    torch::optim::AdamWOptions(config_.stage2_lr).weight_decay(0.0)));
  }
  optimizer_ = std::make_unique<nn::FusedAdamW>(std::move(groups), torch::optim::AdamWOptions(config_.stage2_lr));
  optimizer_->set_threads(shard_threads_.get());
}

double CriticTrainer::stage2_step(const CriticBatch& batch) {
  if (stage_ != 2) throw Error("stage2_step before begin_stage2");
  // Frozen parts in eval mode: dropout in TempEnc must not change the inputs of G_psi.
  model_->eval();
  const nn::TrainStep step{optimizer_.get(), model_->correction_parameters(), config_.grad_clip, gradient_hook_};
  double loss = 0.0;
  if (sharded(2)) {
    loss = step.with_gradient([&] { return sharded_gradient(2, batch); });
  } else {
    loss = step([&] { return stage2_loss(model_->forward(batch.input), batch, shard_counts_); });
  }
  if (!shard_counts_) check_finite(loss, 2, "training step");
  return loss;
}

double CriticTrainer::train_step(int stage, const std::vector<FrameChunk>& chunks) {
  if (!group_) {
    CriticBatch b = frames_.batch(chunks, config_.chunk_len, config_.context_radius());
    return stage == 1 ? stage1_step(b) : stage2_step(b);
  }
  const auto [begin, end] =
      dist::shard_range(static_cast<int64_t>(chunks.size()), group_->rank(), group_->world_size());
  const std::vector<FrameChunk> mine(chunks.begin() + begin, chunks.begin() + end);
  CriticBatch b;
  GlobalFrameCounts counts;
  if (!mine.empty()) {
    b = frames_.batch(mine, config_.chunk_len, config_.context_radius());
    counts = local_frame_counts(b);
  }
  const std::vector<double> totals =
      group_->all_reduce_sum({counts.valid, counts.phase_known, counts.progress_known}, "the critic's batch counts");
  const GlobalFrameCounts global{totals[0], totals[1], totals[2]};
  double local = 0.0;
  if (!mine.empty()) {
    shard_counts_ = &global;
    try {
      local = stage == 1 ? stage1_step(b) : stage2_step(b);
    } catch (...) {
      shard_counts_ = nullptr;
      throw;
    }
    shard_counts_ = nullptr;
  } else {
    // No chunk of this batch here: the step still takes part in the all-reduce, with no
    // gradient of its own, so that every rank applies the same update.
    if (stage == 1)
      model_->train();
    else
      model_->eval();
    const nn::TrainStep step{optimizer_.get(),
                             stage == 1 ? model_->stage1_parameters() : model_->correction_parameters(),
                             config_.grad_clip, gradient_hook_};
    step([&] { return torch::zeros({}, torch::TensorOptions().dtype(torch::kFloat32).requires_grad(true)); });
  }
  const double loss = group_->all_reduce_sum({local}, "the critic's loss")[0];
  check_finite(loss, stage, "training step");
  return loss;
}

std::vector<std::vector<FrameChunk>> CriticTrainer::epoch_batches() {
  const int64_t L = config_.chunk_len;
  std::vector<FrameChunk> chunks;
  for (int64_t e : train_) {
    // A random shift per episode and epoch moves chunk borders, so no frame is always at an edge.
    auto c = frames_.chunks_of(e, L, rng_.integer(0, L - 1));
    chunks.insert(chunks.end(), c.begin(), c.end());
  }
  rng_.shuffle(chunks);
  std::vector<std::vector<FrameChunk>> batches;
  for (size_t i = 0; i < chunks.size(); i += static_cast<size_t>(config_.chunks_per_batch)) {
    size_t end = std::min(chunks.size(), i + static_cast<size_t>(config_.chunks_per_batch));
    batches.emplace_back(chunks.begin() + static_cast<std::ptrdiff_t>(i),
                         chunks.begin() + static_cast<std::ptrdiff_t>(end));
  }
  return batches;
}

std::pair<double, double> CriticTrainer::evaluate(int stage, const std::vector<int64_t>& episodes) {
  if (episodes.empty()) return {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()};
  torch::NoGradGuard no_grad;
  model_->eval();
  const int64_t L = config_.eval_chunk_len;
  const size_t chunks_per_pass = static_cast<size_t>(std::max<int64_t>(1, config_.eval_batch_frames / L));
  std::vector<FrameChunk> chunks;
  for (int64_t e : episodes) {
    auto c = frames_.chunks_of(e, L, 0);
    chunks.insert(chunks.end(), c.begin(), c.end());
  }
  torch::Tensor max_cost = frames_.max_cost_by_head();
  // Sums over the passes [first, end) on `model`: loss x frames, |error| in return units, frames.
  auto accumulate = [&](GlcCritic& model, int64_t first, int64_t end) {
    std::array<double, 3> sums{0.0, 0.0, 0.0};
    for (size_t i = static_cast<size_t>(first) * chunks_per_pass;
         i < std::min(chunks.size(), static_cast<size_t>(end) * chunks_per_pass); i += chunks_per_pass) {
      std::vector<FrameChunk> part(
          chunks.begin() + static_cast<std::ptrdiff_t>(i),
          chunks.begin() + static_cast<std::ptrdiff_t>(std::min(chunks.size(), i + chunks_per_pass)));
      CriticBatch b = frames_.batch(part, L, config_.context_radius());
      CriticOutput out = model->forward(b.input);
      const int64_t n = b.valid.sum().item<int64_t>();
      torch::Tensor loss = stage == 1 ? stage1_losses(out, b, config_).total : stage2_loss(out, b);
      sums[0] += loss.item<double>() * static_cast<double>(n);
      torch::Tensor valid = b.valid.nonzero().squeeze(1);
      torch::Tensor pred = (stage == 1 ? out.cost_raw : out.cost_hat).index_select(0, valid);
      torch::Tensor scale = max_cost.index_select(0, b.input.head.index_select(0, valid));
      sums[1] += ((pred - b.cost_norm.index_select(0, valid)).abs() * scale).sum().item<double>();
      sums[2] += static_cast<double>(n);
    }
    return sums;
  };
  // With a group each rank evaluates its contiguous share of the passes; the sums are added.
  const int64_t passes = static_cast<int64_t>((chunks.size() + chunks_per_pass - 1) / chunks_per_pass);
  const auto [first_pass, end_pass] =
      group_ ? dist::shard_range(passes, group_->rank(), group_->world_size()) : std::pair<int64_t, int64_t>{0, passes};
  std::array<double, 3> sums{0.0, 0.0, 0.0};
  if (shard_threads_) {
    // In-process shards take contiguous parts of the passes; their sums are added in shard order.
    replicas_->link();
    const int shards = shard_threads_->shards();
    std::vector<std::array<double, 3>> parts(static_cast<size_t>(shards), {0.0, 0.0, 0.0});
    shard_threads_->run([&](int s) {
      torch::NoGradGuard shard_no_grad;  // grad mode is per thread
      const auto [begin, end] = nn::shard_bounds(end_pass - first_pass, s, shards);
      parts[static_cast<size_t>(s)] = accumulate(replicas_->module(s), first_pass + begin, first_pass + end);
    });
    for (const auto& p : parts)
      for (size_t k = 0; k < 3; ++k) sums[k] += p[k];
  } else {
    sums = accumulate(model_, first_pass, end_pass);
  }
  double loss_sum = sums[0], abs_sum = sums[1];
  int64_t frames = static_cast<int64_t>(sums[2]);
  if (group_) {
    const std::vector<double> totals =
        group_->all_reduce_sum({loss_sum, abs_sum, static_cast<double>(frames)}, "the critic's validation");
    loss_sum = totals[0];
    abs_sum = totals[1];
    frames = static_cast<int64_t>(totals[2]);
  }
  return {loss_sum / static_cast<double>(frames), abs_sum / static_cast<double>(frames)};
}

std::vector<CriticEpochLog> CriticTrainer::run_stage(int stage, int epochs, bool progress_bar) {
  std::vector<CriticEpochLog> log_entries;
  if (epochs <= 0) return log_entries;
  const int64_t steps_per_epoch = static_cast<int64_t>(epoch_batches().size());
  ProgressBar bar("critic stage " + std::to_string(stage), steps_per_epoch * epochs, progress_bar);
  double best = std::numeric_limits<double>::infinity();
  std::vector<torch::Tensor> best_state = snapshot(*model_);
  int since_best = 0;
  for (epoch_ = 1; epoch_ <= epochs; ++epoch_) {
    double train_sum = 0.0;
    int64_t steps = 0;
    for (const auto& chunks : epoch_batches()) {
      train_sum += train_step(stage, chunks);
      ++steps;
      bar.advance();
    }
    CriticEpochLog entry;
    entry.stage = stage;
    entry.epoch = epoch_;
    entry.train_loss = train_sum / static_cast<double>(std::max<int64_t>(steps, 1));
    std::tie(entry.valid_loss, entry.valid_mae) = evaluate(stage, valid_);
    // Without validation episodes, early stopping watches the training loss.
    const double watched = std::isfinite(entry.valid_loss) ? entry.valid_loss : entry.train_loss;
    check_finite(watched, stage, "validation");
    entry.improved = watched < best;
    if (entry.improved) {
      best = watched;
      best_state = snapshot(*model_);
      since_best = 0;
    } else {
      ++since_best;
    }
    char figures[200];
    std::snprintf(figures, sizeof figures, "ep %d train %.4f valid %.4f MAE %.2f", epoch_, entry.train_loss,
                  entry.valid_loss, entry.valid_mae);
    bar.set_postfix(figures);
    log().info("critic stage {} epoch {}/{}: train loss {:.5f}, valid loss {:.5f}, valid MAE {:.3f} (return units){}",
               stage, epoch_, epochs, entry.train_loss, entry.valid_loss, entry.valid_mae, entry.improved ? " *" : "");
    log_entries.push_back(entry);
    if (since_best >= config_.patience) {
      bar.advance(steps_per_epoch * (epochs - epoch_));
      log().info("critic stage {}: early stop after epoch {} (no improvement for {} epochs)", stage, epoch_,
                 since_best);
      break;
    }
  }
  bar.finish();
  restore(*model_, best_state);
  return log_entries;
}

std::vector<CriticEpochLog> CriticTrainer::run(bool progress_bar) {
  std::vector<CriticEpochLog> all = run_stage(1, config_.stage1_epochs, progress_bar);
  if (config_.uses_correction() && config_.stage2_epochs > 0) {
    begin_stage2();
    auto stage2 = run_stage(2, config_.stage2_epochs, progress_bar);
    all.insert(all.end(), stage2.begin(), stage2.end());
  }
  // A weight that went non-finite in the last step must not reach a checkpoint.
  for (const auto& p : model_->parameters()) {
    if (!torch::isfinite(p).all().item<bool>())
      throw Error("non-finite critic weights after training; nothing was written");
  }
  return all;
}

}  // namespace pace

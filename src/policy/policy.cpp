#include "policy/policy.h"

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>

#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"
#include "core/rng.h"
#include "dist/process_group.h"
#include "dist/tensor_collectives.h"
#include "nn/checkpoint.h"
#include "nn/data_parallel_shards.h"
#include "nn/lr_schedule.h"
#include "nn/torch_runtime.h"
#include "nn/train_step.h"
#include "nn/weight_average.h"
#include "policy/flow_policy.h"
#include "policy/objectives.h"
#include "policy/policy_chunks.h"
#include "policy/sharded_objective.h"

namespace pace {

namespace {
constexpr const char* kCheckpointKind = "pace_flow_policy";

std::vector<ObsKeyInfo> episode_obs_keys(const Episode& e) {
  std::vector<ObsKeyInfo> keys;
  for (const auto& [key, arr] : e.float_obs)
    keys.push_back({key, std::vector<int64_t>(arr.shape.begin() + 1, arr.shape.end()), false});
  for (const auto& [key, arr] : e.image_obs)
    keys.push_back({key, std::vector<int64_t>(arr.shape.begin() + 1, arr.shape.end()), true});
  return keys;
}

std::vector<float> tensor_values(const torch::Tensor& t) {
  torch::Tensor c = t.detach().to(torch::kFloat32).contiguous();
  return std::vector<float>(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
}
}  // namespace

struct Policy::Impl {
  PolicyConfig config;
  nn::ObservationLayout layout;
  ConditionBranches trained;
  std::vector<std::string> history;
  FlowPolicy model{nullptr};

  std::string to_json() const {
    nlohmann::json j;
    j["kind"] = kCheckpointKind;
    j["objective"] = objective_name(config.objective);
    j["config"] = nlohmann::json::parse(config.to_json());
    j["layout"] = nlohmann::json::parse(layout.to_json());
    j["chunk_len"] = config.chunk_len;
    j["action_dim"] = config.action_dim;
    j["action_mean"] = tensor_values(model->action_mean());
    j["action_std"] = tensor_values(model->action_std());
    j["trained_branches"] = trained.to_string();
    j["objective_history"] = history;
    return j.dump();
  }
};

Policy Policy::train_files(const PolicyTrainRequest& request, PolicyTrainSummary* summary) {
  const PolicyConfig& config = request.config;
  config.validate();
  if (objective_needs_labels(config.objective) && request.labels_path.empty()) {
    throw Error("objective '" + objective_name(config.objective) +
                    "' needs credit labels: pass --labels (from `pace credit label`)",
                {request.data_path, "", "labels"});
  }
  EpisodeReader reader(request.data_path);
  LabelsFile labels;
  const bool has_labels = !request.labels_path.empty();
  if (has_labels) {
    labels = read_labels(request.labels_path);
    check_labels_match(labels, request.labels_path, reader);
  }
  std::unique_ptr<Policy> init;
  ReadOptions options;
  if (!request.init_path.empty()) {
    init = std::make_unique<Policy>(Policy::load(request.init_path));
    init->check_compatible(reader);
    options = init->read_options();
  } else if (!config.encoder.obs_keys.empty()) {
    options.only_obs_keys = std::set<std::string>(config.encoder.obs_keys.begin(), config.encoder.obs_keys.end());
  }
  Dataset data = load_dataset(request.data_path, options);
  return train(data, request, has_labels ? &labels : nullptr, init.get(), summary);
}

PolicyTrainRequest policy_train_request(const PolicyConfig& config, const std::string& data_name,
                                        const std::string& labels_name) {
  PolicyTrainRequest r;
  r.config = config;
  r.data_path = data_name;
  r.labels_path = labels_name;
  return r;
}

namespace {

// A guided branch trained on a handful of frames is noise that guidance then amplifies (FACD
// trained with 17 negative frames of 7,005 sampled at 56% where its incoming policy scored 73%):
// a branch with fewer than max(1, min_branch_fraction * frames) frames is not trained. FACD
// falls back to PR-CFG (or to SFT when the positive branch is thin too), PR-CFG to SFT, with a
// warning; the returned text says what happened (empty: nothing). Our deviation: the paper
// does not say what a round with (almost) no negatives or positives does.
std::string fall_back_from_thin_branches(PolicyConfig& config, int64_t frames, int64_t positives, int64_t negatives,
                                         const std::string& labels_file) {
  const int64_t least = std::max<int64_t>(
      1, static_cast<int64_t>(std::ceil(config.min_branch_fraction * static_cast<double>(frames))));
  const PolicyObjective asked = config.objective;
  if (config.objective == PolicyObjective::kFacd && negatives < least) config.objective = PolicyObjective::kPrcfg;
  if (config.objective == PolicyObjective::kPrcfg && positives < least) config.objective = PolicyObjective::kSft;
  if (config.objective == asked) return "";
  const std::string text = objective_name(asked) + " -> " + objective_name(config.objective) + ": " +
                           std::to_string(positives) + " positive and " + std::to_string(negatives) +
                           " negative frames of " + std::to_string(frames) + " (a branch needs " +
                           std::to_string(least) + ", min_branch_fraction " +
                           std::to_string(config.min_branch_fraction) + ")";
  log().warn("{}: {}", labels_file.empty() ? "policy" : labels_file, text);
  return text;
}

void check_train_inputs(const PolicyConfig& config, const Dataset& data, bool has_labels, bool has_init,
                        const std::string& data_file) {
  if (objective_needs_labels(config.objective) && !has_labels) {
    throw Error("objective '" + objective_name(config.objective) + "' needs credit labels", {data_file, "", "labels"});
  }
  if (config.action_dim != kActionDim) {
    throw Error("the policy's action_dim is " + std::to_string(config.action_dim) + ", the data's actions have " +
                    std::to_string(kActionDim),
                {has_init ? std::string("--init") : data_file, "", "action_dim"});
  }
  if (data.episodes.empty()) throw Error("no episodes to train the policy on", {data_file, "", ""});
}

// A fresh policy's observation layout: the config's keys, checked against every episode.
nn::ObservationLayout choose_layout(const std::vector<const Episode*>& episodes, const PolicyConfig& config,
                                    const std::string& data_file) {
  nn::ObservationLayout layout =
      nn::choose_observation_layout(episode_obs_keys(*episodes.front()), config.encoder.obs_keys,
                                    config.encoder.instruction, {data_file, episodes.front()->info.name, ""});
  for (const Episode* e : episodes)
    nn::check_observation_layout(layout, episode_obs_keys(*e), {data_file, e->info.name, ""});
  return layout;
}

// The labels' `condition` column of every episode.
std::map<std::string, std::vector<int16_t>> label_conditions(const std::vector<const Episode*>& episodes,
                                                             const LabelsFile& labels, const std::string& labels_file) {
  std::map<std::string, std::vector<int16_t>> conditions;
  for (const Episode* e : episodes) {
    auto it = labels.episodes.find(e->info.name);
    if (it == labels.episodes.end()) throw Error("labels have no entry for this demo", {labels_file, e->info.name, ""});
    auto col = it->second.ints.find("condition");
    if (col == it->second.ints.end()) {
      throw Error("labels have no condition column (run `pace credit label`)", {labels_file, e->info.name, "condition"});
    }
    conditions[e->info.name] = col->second;
  }
  return conditions;
}

// Start from the incoming policy: every parameter and buffer, normalisation included.
void copy_weights(FlowPolicy& from, FlowPolicy& to) {
  torch::NoGradGuard no_grad;
  auto src_params = from->named_parameters();
  for (auto& p : to->named_parameters()) p.value().copy_(src_params[p.key()]);
  auto src_buffers = from->named_buffers();
  for (auto& b : to->named_buffers()) b.value().copy_(src_buffers[b.key()]);
}

}  // namespace

Policy Policy::train(const Dataset& data, const PolicyTrainRequest& request, const LabelsFile* labels,
                     const Policy* init, PolicyTrainSummary* summary) {
  const std::string& data_file = request.data_path;
  const std::string& labels_file = request.labels_path;
  PolicyConfig config = request.config;
  if (init) config.keep_architecture_of(init->config());
  config.validate();
  check_train_inputs(config, data, labels != nullptr, init != nullptr, data_file);
  set_torch_threads(config.threads);

  auto impl = std::make_shared<Impl>();
  std::vector<const Episode*> episodes;
  for (const auto& e : data.episodes) episodes.push_back(&e);
  if (init) {
    impl->layout = init->layout();
    for (const Episode* e : episodes) init->check_compatible(*e, data_file);
  } else {
    impl->layout = choose_layout(episodes, config, data_file);
  }

  const std::map<std::string, std::vector<int16_t>> conditions =
      labels && config.objective != PolicyObjective::kSft ? label_conditions(episodes, *labels, labels_file)
                                                          : std::map<std::string, std::vector<int16_t>>{};
  PolicyChunks chunks(episodes, impl->layout, config.chunk_len, config.encoder.instruction_vocab,
                      config.encoder.max_words, conditions, labels_file.empty() ? data_file : labels_file);
  const int64_t positive_frames = chunks.count_condition(kBranchPositive);
  const int64_t negative_frames = chunks.count_condition(kBranchNegative);
  const std::string fallback = fall_back_from_thin_branches(config, chunks.num_frames(), positive_frames,
                                                            negative_frames, labels_file);

  torch::manual_seed(static_cast<uint64_t>(config.seed));
  impl->model = FlowPolicy(config, impl->layout);
  if (init) {
    copy_weights(init->impl_->model, impl->model);
    impl->trained = init->trained();
    impl->history = init->objective_history();
  } else {
    impl->model->fit_action_normalization(chunks.actions());
    impl->model->encoder()->fit_normalization(chunks.vector_obs());
  }
  impl->model->set_encoder_frozen(config.freeze_encoder);
  const ConditionBranches now = trained_branches(config.objective);
  impl->trained.none = impl->trained.none || now.none;
  impl->trained.positive = impl->trained.positive || now.positive;
  impl->trained.negative = impl->trained.negative || now.negative;
  impl->history.push_back(objective_name(config.objective));
  impl->config = config;

  PolicyTrainSummary local;
  PolicyTrainSummary& sum = summary ? *summary : local;
  sum = PolicyTrainSummary{};
  sum.frames = chunks.num_frames();
  sum.episodes = static_cast<int64_t>(episodes.size());
  sum.positive_frames = positive_frames;
  sum.negative_frames = negative_frames;
  sum.fallback = fallback;

  dist::ProcessGroup* group = request.group.get();
  if (group) {
    // As DDP does: every rank starts from rank 0's weights and normalisation. They are equal
    // anyway for one seed and one data set; this keeps the ranks in step even if a rank's
    // floating-point initialisation differed (another CPU, another BLAS).
    std::vector<torch::Tensor> state = impl->model->parameters();
    for (auto& b : impl->model->buffers()) state.push_back(b);
    dist::broadcast(*group, state, 0, "the policy's initial weights");
  }
  // Several threads in one process: in-process shards of every batch (nn/data_parallel_shards.h),
  // LibTorch's own pool at one thread until training ends; the optimiser's and the clipping's
  // passes are shared out over the same threads.
  std::unique_ptr<nn::ShardThreads> shard_threads;
  std::unique_ptr<nn::ShardReplicas<FlowPolicy>> replicas;
  if (!group && config.threads > 1) {
    shard_threads = std::make_unique<nn::ShardThreads>(config.threads);
    replicas = std::make_unique<nn::ShardReplicas<FlowPolicy>>(impl->model, config.threads,
                                                               [&] { return FlowPolicy(config, impl->layout); });
  }
  nn::FusedAdamW optimizer(impl->model->trainable_parameters(),
                           torch::optim::AdamWOptions(config.lr).weight_decay(config.weight_decay));
  optimizer.set_threads(shard_threads.get());
  at::Generator generator = at::detail::createCPUGenerator(static_cast<uint64_t>(config.seed));
  // The unconditional term's own batch: PR-CFG and FACD have one; SFT and ReCAP train one term.
  const bool own_unconditional_batch =
      config.unconditional_batch > 0 &&
      (config.objective == PolicyObjective::kPrcfg || config.objective == PolicyObjective::kFacd);
  ChunkStartSampler sampler(chunks, config.batch_size, config.demo_fraction, static_cast<uint64_t>(config.seed),
                            own_unconditional_batch ? config.unconditional_batch : 0,
                            config.unconditional_set == UnconditionalSet::kSuccesses);
  const int64_t unconditional_only = sampler.unconditional_only();
  // The unconditional term alone for the first steps (PolicyConfig::unconditional_first_steps):
  // the same terms, draws and batches, the conditional ones weighing 0.
  PolicyConfig unconditional_alone = config;
  unconditional_alone.beta_pos = 0.0;
  unconditional_alone.facd_w = 0.0;

  std::unique_ptr<dist::GradientAllReduce> all_reduce;
  if (group) all_reduce = std::make_unique<dist::GradientAllReduce>(*group);
  const nn::TrainStep train_step{&optimizer, impl->model->trainable_parameters(), config.grad_clip,
                                 all_reduce ? all_reduce->hook() : nn::GradientHook()};
  nn::WeightAverage average(impl->model->trainable_parameters(), config.ema_decay);
  impl->model->train();
  const auto train_start = std::chrono::steady_clock::now();
  ProgressBar bar("policy " + objective_name(config.objective), config.steps, request.progress_bar);
  for (int step = 1; step <= config.steps; ++step) {
    const double lr =
        nn::scheduled_lr(config.lr_schedule, config.lr, step, config.steps, config.warmup_steps, config.lr_min_ratio);
    for (auto& group : optimizer.param_groups()) static_cast<torch::optim::AdamWOptions&>(group.options()).lr(lr);
    // Every rank draws the same global batch (the sampler is seeded alike) and takes its share.
    const torch::Tensor frames = sampler.next();
    const PolicyConfig& step_config = step <= config.unconditional_first_steps ? unconditional_alone : config;
    ObjectiveLoss loss;
    double value = 0.0;
    if (replicas) {
      value = train_step.with_gradient([&] {
        loss = sharded_objective_gradient(*shard_threads, *replicas, chunks, frames, unconditional_only,
                                          config.objective, step_config, generator);
        return loss.loss.item<double>();
      });
    } else if (!group) {
      PolicyBatch batch = chunks.batch(frames);
      batch.actions = impl->model->normalize_actions(batch.actions);
      batch.unconditional_only = unconditional_only;
      value = train_step.with_gradient([&] {
        loss = objective_gradient(impl->model, config.objective, batch, step_config, generator);
        return loss.loss.item<double>();
      });
    } else {
      const auto [begin, end] = dist::shard_range(frames.size(0), group->rank(), group->world_size());
      BatchShard shard = chunks.shard(frames, begin, end);
      shard.unconditional_only = unconditional_only;
      PolicyBatch batch = chunks.batch(frames.slice(0, begin, end));
      batch.actions = impl->model->normalize_actions(batch.actions);
      train_step.with_gradient([&] {
        loss = objective_gradient(impl->model, config.objective, batch, step_config, generator, &shard);
        return loss.loss.item<double>();
      });
      // The shares sum to the global batch's loss; every rank sees the same value (so a
      // non-finite one stops all of them at the same step).
      const std::vector<double> totals = group->all_reduce_sum(
          {loss.loss.item<double>(), loss.unconditional_sum, static_cast<double>(loss.unconditional_terms),
           loss.conditional_sum, static_cast<double>(loss.conditional_terms)},
          "the policy's loss");
      value = totals[0];
      const double nan = std::numeric_limits<double>::quiet_NaN();
      loss.unconditional = totals[2] > 0 ? totals[1] / totals[2] : nan;
      loss.conditional = totals[4] > 0 ? totals[3] / totals[4] : nan;
    }
    if (!std::isfinite(value))
      throw Error("policy loss is not finite at step " + std::to_string(step), {data_file, "", "lr"});
    average.update();
    if (step % std::max(request.log_every, 1) == 0 || step == config.steps) {
      sum.log.push_back({step, value, loss.unconditional, loss.conditional});
    }
    char postfix[64];
    std::snprintf(postfix, sizeof(postfix), "loss %.4f", value);
    bar.set_postfix(postfix);
    bar.advance();
  }
  bar.finish();
  sum.train_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - train_start).count();
  if (all_reduce) sum.all_reduce_s = all_reduce->total_seconds();
  average.copy_to_parameters();
  impl->model->eval();
  return Policy(impl);
}

void Policy::save(const std::string& path) const { nn::save_checkpoint(path, *impl_->model, impl_->to_json()); }

Policy Policy::load(const std::string& path) {
  const std::string text = nn::read_checkpoint_config(path);
  auto impl = std::make_shared<Impl>();
  try {
    auto j = nlohmann::json::parse(text);
    if (j.value("kind", std::string()) != kCheckpointKind) {
      throw Error("not a policy checkpoint (kind '" + j.value("kind", std::string()) + "')", {path, "", "pace_config"});
    }
    impl->config = PolicyConfig::from_json(j.at("config").dump());
    impl->layout = nn::ObservationLayout::from_json(j.at("layout").dump());
    impl->trained = ConditionBranches::from_string(j.at("trained_branches").get<std::string>());
    impl->history = j.at("objective_history").get<std::vector<std::string>>();
  } catch (const nlohmann::json::exception& e) {
    throw Error(std::string("policy checkpoint config is malformed: ") + e.what(), {path, "", "pace_config"});
  } catch (const Error& e) {
    throw Error(e.message(), {path, e.context().episode, e.context().key});
  }
  impl->model = FlowPolicy(impl->config, impl->layout);
  nn::load_checkpoint_weights(path, *impl->model);
  impl->model->set_encoder_frozen(impl->config.freeze_encoder);
  impl->model->eval();
  return Policy(impl);
}

const PolicyConfig& Policy::config() const { return impl_->config; }
const nn::ObservationLayout& Policy::layout() const { return impl_->layout; }
const ConditionBranches& Policy::trained() const { return impl_->trained; }
const std::vector<std::string>& Policy::objective_history() const { return impl_->history; }
std::vector<float> Policy::action_mean() const { return tensor_values(impl_->model->action_mean()); }
std::vector<float> Policy::action_std() const { return tensor_values(impl_->model->action_std()); }
std::string Policy::to_json() const { return impl_->to_json(); }

ReadOptions Policy::read_options() const {
  ReadOptions options;
  options.images = false;
  for (const auto& k : impl_->layout.keys) {
    options.only_obs_keys.insert(k.key);
    if (k.is_image) options.images = true;
  }
  return options;
}

void Policy::check_compatible(const EpisodeReader& reader) const {
  for (const auto& info : reader.episodes()) {
    nn::check_observation_layout(impl_->layout, reader.obs_keys(info.name), {reader.path(), info.name, ""});
  }
}

void Policy::check_compatible(const Episode& episode, const std::string& file) const {
  nn::check_observation_layout(impl_->layout, episode_obs_keys(episode), {file, episode.info.name, ""});
}

namespace {
// The checks every act() makes before sampling.
void check_act_frames(const Episode& episode, const std::vector<int64_t>& frames) {
  for (int64_t f : frames) {
    if (f < 0 || f >= episode.length()) {
      throw Error(
          "frame " + std::to_string(f) + " is outside the episode (" + std::to_string(episode.length()) + " frames)",
          {"", episode.info.name, ""});
    }
  }
}

std::vector<std::vector<float>> chunk_rows(torch::Tensor actions, size_t frames) {
  actions = actions.reshape({static_cast<int64_t>(frames), -1}).contiguous();
  std::vector<std::vector<float>> out;
  for (int64_t i = 0; i < actions.size(0); ++i) out.push_back(tensor_values(actions[i]));
  return out;
}
}  // namespace

std::vector<std::vector<float>> Policy::act(const Episode& episode, const std::vector<int64_t>& frames,
                                            const GuidanceRule& rule, uint64_t seed) const {
  check_guidance_supported(impl_->trained, rule, "");
  check_compatible(episode);
  check_act_frames(episode, frames);
  if (frames.empty()) return {};
  PolicyChunks chunks({&episode}, impl_->layout, impl_->config.chunk_len, impl_->config.encoder.instruction_vocab,
                      impl_->config.encoder.max_words, {});
  at::Generator generator = at::detail::createCPUGenerator(seed);
  torch::Tensor actions = impl_->model->act(chunks.observations(torch::tensor(frames, torch::kInt64)), rule,
                                            impl_->config.flow_steps, generator);
  return chunk_rows(actions, frames.size());
}

std::vector<std::vector<float>> Policy::act(const Episode& episode, const std::vector<int64_t>& frames,
                                            const GuidanceRule& rule, const std::vector<uint64_t>& row_seeds) const {
  check_guidance_supported(impl_->trained, rule, "");
  check_compatible(episode);
  check_act_frames(episode, frames);
  if (row_seeds.size() != frames.size()) {
    throw Error("act: " + std::to_string(row_seeds.size()) + " row seeds for " + std::to_string(frames.size()) +
                " frames");
  }
  if (frames.empty()) return {};
  PolicyChunks chunks({&episode}, impl_->layout, impl_->config.chunk_len, impl_->config.encoder.instruction_vocab,
                      impl_->config.encoder.max_words, {});
  std::vector<torch::Tensor> rows;
  for (uint64_t seed : row_seeds) {
    at::Generator generator = at::detail::createCPUGenerator(seed);
    rows.push_back(torch::randn({impl_->config.chunk_len, impl_->config.action_dim}, generator,
                                torch::TensorOptions().dtype(torch::kFloat32)));
  }
  torch::Tensor actions = impl_->model->act_from_noise(chunks.observations(torch::tensor(frames, torch::kInt64)),
                                                       torch::stack(rows), rule, impl_->config.flow_steps);
  return chunk_rows(actions, frames.size());
}

}  // namespace pace

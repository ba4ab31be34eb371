#include "critic/critic.h"

#include <torch/torch.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <cmath>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "core/error.h"
#include "core/json_number.h"
#include "core/log.h"
#include "critic/critic_frames.h"
#include "critic/critic_trainer.h"
#include "critic/glc_critic.h"
#include "nn/checkpoint.h"
#include "nn/torch_runtime.h"
#include "targets/phase_progress.h"

namespace pace {

namespace {
constexpr const char* kCheckpointKind = "pace-glc-critic";
constexpr int kCheckpointVersion = 1;
}  // namespace

struct Critic::Impl {
  CriticConfig config;
  RemainingCostModel cost_model;
  nn::ObservationLayout layout;
  std::vector<CriticTask> tasks;
  std::map<int64_t, int64_t> head_of_task;
  std::vector<CriticEpochLog> log;
  std::vector<std::string> validation;
  GlcCritic model{nullptr};
  double all_reduce_s = 0.0;  // of the last train(), not saved
  int64_t all_reduce_steps = 0;

  void index_tasks() {
    head_of_task.clear();
    for (size_t i = 0; i < tasks.size(); ++i) head_of_task[tasks[i].task_id] = static_cast<int64_t>(i);
  }
  std::string to_json() const;
};

std::string Critic::Impl::to_json() const {
  nlohmann::json j;
  j["kind"] = kCheckpointKind;
  j["version"] = kCheckpointVersion;
  j["critic"] = nlohmann::json::parse(config.to_json());
  j["cost_model"] = nlohmann::json::parse(cost_model.to_json());
  j["obs_layout"] = nlohmann::json::parse(layout.to_json());
  j["tasks"] = nlohmann::json::array();
  for (const auto& t : tasks)
    j["tasks"].push_back({{"task_id", t.task_id}, {"num_phases", t.num_phases}, {"name", t.name}});
  j["training_log"] = nlohmann::json::array();
  for (const auto& e : log) {
    j["training_log"].push_back({{"stage", e.stage},
                                 {"epoch", e.epoch},
                                 {"train_loss", json_number(e.train_loss)},
                                 {"valid_loss", json_number(e.valid_loss)},
                                 {"valid_mae", json_number(e.valid_mae)},
                                 {"improved", e.improved}});
  }
  j["validation_episodes"] = validation;
  return j.dump();
}

// ---------------------------------------------------------------------------------------
// Training

namespace {

// The episodes of all sources in order, with the file each came from.
struct TrainingEpisodes {
  std::vector<const Episode*> episodes;
  std::vector<std::string> file;
  std::vector<EpisodeInfo> infos;
};

TrainingEpisodes gather_episodes(const std::vector<CriticSource>& sources) {
  TrainingEpisodes out;
  for (const auto& s : sources) {
    for (const auto& e : s.dataset.episodes) {
      out.episodes.push_back(&e);
      out.file.push_back(s.file);
      out.infos.push_back(e.info);
    }
  }
  if (out.episodes.empty()) throw Error("no episodes to train the critic on", {sources.front().file, "", ""});
  return out;
}

// The observation layout, from the first episode (all others must match it).
nn::ObservationLayout critic_layout(const TrainingEpisodes& data, const CriticConfig& config) {
  const Episode& first = *data.episodes.front();
  std::vector<ObsKeyInfo> available;
  for (const auto& [key, arr] : first.float_obs) {
    available.push_back({key, std::vector<int64_t>(arr.shape.begin() + 1, arr.shape.end()), false});
  }
  for (const auto& [key, arr] : first.image_obs) {
    available.push_back({key, std::vector<int64_t>(arr.shape.begin() + 1, arr.shape.end()), true});
  }
  return nn::choose_observation_layout(available, config.encoder.obs_keys, config.encoder.instruction,
                                       {data.file.front(), first.info.name, ""});
}

// The task set: K_ph from the stored phase count or the largest label seen. A variant with a
// phase or progress head needs phase labels for every task.
std::vector<CriticTask> critic_tasks(const TrainingEpisodes& data, const CriticConfig& config,
                                     const std::string& first_file) {
  std::map<int64_t, CriticTask> tasks;
  std::map<int64_t, bool> has_phase_labels;
  for (const Episode* e : data.episodes) {
    CriticTask& t = tasks[e->info.task_id];
    t.task_id = e->info.task_id;
    if (t.name.empty()) t.name = e->info.task_name;
    int64_t k = std::max<int64_t>(e->info.num_phases, 1);
    for (int16_t ph : e->phase) k = std::max<int64_t>(k, ph + 1);
    t.num_phases = std::max(t.num_phases, k);
    for (int16_t ph : e->phase) {
      if (ph >= 0) has_phase_labels[t.task_id] = true;
    }
  }
  std::vector<CriticTask> out;
  for (const auto& [id, t] : tasks) {
    if ((config.uses_phase() || config.uses_progress()) && !has_phase_labels[id]) {
      throw Error("critic variant '" + variant_name(config.variant) +
                      "' needs phase labels, but no episode of task_id " + std::to_string(id) +
                      " has any (use --variant raw)",
                  {first_file, "", "phase"});
    }
    out.push_back(t);
  }
  return out;
}

// Episode-level split (indices into gather_episodes' order, ascending): a source's mask/valid
// demos are validation (mask/train, when present, the training set, else the rest); sources
// without masks are split per task by a seeded shuffle.
std::pair<std::vector<int64_t>, std::vector<int64_t>> split_episodes(const std::vector<CriticSource>& sources,
                                                                     const CriticConfig& config) {
  std::vector<int64_t> train_idx, valid_idx;
  std::map<int64_t, std::vector<int64_t>> unsplit_by_task;
  int64_t index = 0;
  for (const auto& s : sources) {
    auto valid_mask = s.dataset.info.masks.find("valid");
    auto train_mask = s.dataset.info.masks.find("train");
    const bool has_valid = valid_mask != s.dataset.info.masks.end() && !valid_mask->second.empty();
    std::set<std::string> valid_names, train_names;
    if (has_valid) valid_names.insert(valid_mask->second.begin(), valid_mask->second.end());
    if (has_valid && train_mask != s.dataset.info.masks.end()) {
      train_names.insert(train_mask->second.begin(), train_mask->second.end());
    }
    for (const auto& e : s.dataset.episodes) {
      if (!has_valid) {
        unsplit_by_task[e.info.task_id].push_back(index);
      } else if (valid_names.count(e.info.name)) {
        valid_idx.push_back(index);
      } else if (train_names.empty() || train_names.count(e.info.name)) {
        train_idx.push_back(index);
      }
      ++index;
    }
  }
  Rng split_rng = Rng(static_cast<uint64_t>(config.seed)).split(1);
  for (auto& [task, list] : unsplit_by_task) {
    split_rng.shuffle(list);
    int64_t n_valid = 0;
    if (list.size() >= 2 && config.valid_fraction > 0.0) {
      n_valid = std::max<int64_t>(
          1, static_cast<int64_t>(std::llround(config.valid_fraction * static_cast<double>(list.size()))));
      n_valid = std::min<int64_t>(n_valid, static_cast<int64_t>(list.size()) - 1);
    }
    valid_idx.insert(valid_idx.end(), list.begin(), list.begin() + n_valid);
    train_idx.insert(train_idx.end(), list.begin() + n_valid, list.end());
  }
  std::sort(train_idx.begin(), train_idx.end());
  std::sort(valid_idx.begin(), valid_idx.end());
  if (train_idx.empty()) {
    throw Error("no training episodes left after the train/validation split", {sources.front().file, "", "mask/train"});
  }
  return {train_idx, valid_idx};
}

}  // namespace

Critic Critic::train(const std::vector<CriticSource>& sources, const CriticConfig& config, bool progress_bar,
                     dist::ProcessGroup* group) {
  config.validate();
  if (sources.empty()) throw Error("no data to train the critic on");
  set_torch_threads(config.threads);
  auto impl = std::make_shared<Impl>();
  impl->config = config;

  const TrainingEpisodes data = gather_episodes(sources);
  impl->layout = critic_layout(data, config);
  impl->cost_model = RemainingCostModel::fit(data.infos, config.cost);
  impl->tasks = critic_tasks(data, config, sources.front().file);
  impl->index_tasks();
  const auto [train_idx, valid_idx] = split_episodes(sources, config);
  for (int64_t i : valid_idx) {
    impl->validation.push_back(data.file[static_cast<size_t>(i)] + "#" +
                               data.episodes[static_cast<size_t>(i)]->info.name);
  }
  if (valid_idx.empty()) log().warn("critic: no validation episodes; early stopping watches the training loss");

  CriticFrames frames(data.episodes, impl->layout, impl->cost_model, impl->head_of_task, config, sources.front().file);
  torch::manual_seed(static_cast<uint64_t>(config.seed));
  impl->model = GlcCritic(config, impl->layout, impl->tasks);
  impl->model->encoder()->fit_normalization(frames.vector_obs(train_idx));
  log().info("critic: {} variant, {} tasks, {} train / {} valid episodes, {} frames, {} parameters",
             variant_name(config.variant), impl->tasks.size(), train_idx.size(), valid_idx.size(), frames.num_frames(),
             [&] {
               int64_t n = 0;
               for (const auto& p : impl->model->parameters()) n += p.numel();
               return n;
             }());
  CriticTrainer trainer(impl->model, frames, train_idx, valid_idx, config, group);
  impl->log = trainer.run(progress_bar);
  impl->all_reduce_s = trainer.all_reduce_s();
  impl->all_reduce_steps = trainer.all_reduce_steps();
  return Critic(impl);
}

Critic Critic::train_files(const std::vector<std::string>& paths, const CriticConfig& config, bool progress_bar,
                           dist::ProcessGroup* group) {
  return train(read_sources(paths, config), config, progress_bar, group);
}

std::vector<CriticSource> Critic::read_sources(const std::vector<std::string>& paths, const CriticConfig& config) {
  std::vector<CriticSource> sources;
  ReadOptions options;
  if (!config.encoder.obs_keys.empty())
    options.only_obs_keys = std::set<std::string>(config.encoder.obs_keys.begin(), config.encoder.obs_keys.end());
  for (const auto& path : paths) sources.push_back({path, load_dataset(path, options)});
  // Every file must offer the same observation layout as the first one.
  if (sources.size() > 1) {
    for (size_t i = 1; i < sources.size(); ++i) {
      for (const auto& e : sources[i].dataset.episodes) {
        for (const auto& [key, arr] : sources[0].dataset.episodes.at(0).float_obs) {
          auto it = e.float_obs.find(key);
          if (it == e.float_obs.end())
            throw Error("episode lacks an observation key of the first file", {paths[i], e.info.name, "obs/" + key});
          if (it->second.row_size() != arr.row_size())
            throw Error("observation dimension differs from the first file", {paths[i], e.info.name, "obs/" + key});
        }
      }
    }
  }
  return sources;
}

// ---------------------------------------------------------------------------------------
// Checkpoints

void Critic::save(const std::string& path) const { nn::save_checkpoint(path, *impl_->model, impl_->to_json()); }

Critic Critic::load(const std::string& path) {
  const std::string text = nn::read_checkpoint_config(path);
  auto impl = std::make_shared<Impl>();
  try {
    auto j = nlohmann::json::parse(text);
    if (j.value("kind", "") != kCheckpointKind)
      throw Error("not a GLC-Critic checkpoint (kind '" + j.value("kind", "") + "')", {path, "", "kind"});
    if (j.at("version").get<int>() != kCheckpointVersion)
      throw Error("unsupported critic checkpoint version", {path, "", "version"});
    impl->config = CriticConfig::from_json(j.at("critic").dump());
    impl->cost_model = RemainingCostModel::from_json(j.at("cost_model").dump());
    impl->layout = nn::ObservationLayout::from_json(j.at("obs_layout").dump());
    for (const auto& t : j.at("tasks")) {
      impl->tasks.push_back(
          {t.at("task_id").get<int64_t>(), t.at("num_phases").get<int64_t>(), t.at("name").get<std::string>()});
    }
    for (const auto& e : j.at("training_log")) {
      auto num = [](const nlohmann::json& v) {
        return v.is_null() ? std::numeric_limits<double>::quiet_NaN() : v.get<double>();
      };
      impl->log.push_back({e.at("stage").get<int>(), e.at("epoch").get<int>(), num(e.at("train_loss")),
                           num(e.at("valid_loss")), num(e.at("valid_mae")), e.at("improved").get<bool>()});
    }
    impl->validation = j.at("validation_episodes").get<std::vector<std::string>>();
  } catch (const Error& e) {
    if (!e.context().file.empty()) throw;
    throw Error(e.message(), {path, "", e.context().key});
  } catch (const std::exception& e) {
    throw Error(std::string("invalid critic checkpoint configuration: ") + e.what(), {path, "", "pace_config"});
  }
  impl->index_tasks();
  impl->model = GlcCritic(impl->config, impl->layout, impl->tasks);
  nn::load_checkpoint_weights(path, *impl->model);
  impl->model->eval();
  return Critic(impl);
}

const CriticConfig& Critic::config() const { return impl_->config; }
const RemainingCostModel& Critic::cost_model() const { return impl_->cost_model; }
const nn::ObservationLayout& Critic::layout() const { return impl_->layout; }
const std::vector<CriticTask>& Critic::tasks() const { return impl_->tasks; }
const std::vector<CriticEpochLog>& Critic::training_log() const { return impl_->log; }
double Critic::all_reduce_s() const { return impl_->all_reduce_s; }
int64_t Critic::all_reduce_steps() const { return impl_->all_reduce_steps; }
const std::vector<std::string>& Critic::validation_episodes() const { return impl_->validation; }

// ---------------------------------------------------------------------------------------
// Using a critic on data

ReadOptions Critic::read_options() const {
  ReadOptions options;
  options.images =
      std::any_of(impl_->layout.keys.begin(), impl_->layout.keys.end(), [](const ObsKeyInfo& k) { return k.is_image; });
  for (const auto& k : impl_->layout.keys) options.only_obs_keys.insert(k.key);
  if (options.only_obs_keys.empty()) options.images = false;
  return options;
}

namespace {
std::string task_list(const std::vector<CriticTask>& tasks) {
  std::string s;
  for (const auto& t : tasks) s += (s.empty() ? "" : ", ") + std::to_string(t.task_id);
  return "{" + s + "}";
}
}  // namespace

void Critic::check_compatible(const EpisodeReader& reader) const {
  for (const auto& info : reader.episodes()) {
    if (!impl_->head_of_task.count(info.task_id)) {
      throw Error(
          "task_id " + std::to_string(info.task_id) + " is not in the critic's task set " + task_list(impl_->tasks),
          {reader.path(), info.name, "task_id"});
    }
    nn::check_observation_layout(impl_->layout, reader.obs_keys(info.name), {reader.path(), info.name, ""});
  }
}

void Critic::check_compatible(const Episode& episode, const std::string& file) const {
  if (!impl_->head_of_task.count(episode.info.task_id)) {
    throw Error("task_id " + std::to_string(episode.info.task_id) + " is not in the critic's task set " +
                    task_list(impl_->tasks),
                {file, episode.info.name, "task_id"});
  }
  std::vector<ObsKeyInfo> available;
  for (const auto& [key, arr] : episode.float_obs)
    available.push_back({key, std::vector<int64_t>(arr.shape.begin() + 1, arr.shape.end()), false});
  for (const auto& [key, arr] : episode.image_obs)
    available.push_back({key, std::vector<int64_t>(arr.shape.begin() + 1, arr.shape.end()), true});
  nn::check_observation_layout(impl_->layout, available, {file, episode.info.name, ""});
}

CriticPrediction Critic::predict(const Episode& episode) const {
  return predict(std::vector<const Episode*>{&episode}).at(0);
}

std::vector<CriticPrediction> Critic::predict(const std::vector<const Episode*>& episodes,
                                              const std::string& file) const {
  if (episodes.empty()) return {};
  for (const Episode* e : episodes) check_compatible(*e, file);
  torch::NoGradGuard no_grad;
  GlcCritic model = impl_->model;
  model->eval();
  const CriticConfig& cfg = impl_->config;
  CriticFrames frames(episodes, impl_->layout, impl_->cost_model, impl_->head_of_task, cfg, file);
  const int64_t L = cfg.eval_chunk_len;
  const size_t chunks_per_pass = static_cast<size_t>(std::max<int64_t>(1, cfg.eval_batch_frames / L));
  std::vector<FrameChunk> chunks;
  for (int64_t e = 0; e < frames.num_episodes(); ++e) {
    auto c = frames.chunks_of(e, L, 0);
    chunks.insert(chunks.end(), c.begin(), c.end());
  }
  // Per global frame, filled in blocks.
  torch::Tensor cost_raw = torch::zeros({frames.num_frames()}), cost_hat = torch::zeros({frames.num_frames()});
  torch::Tensor phase = torch::full({frames.num_frames()}, -1, torch::kInt64);
  torch::Tensor progress = torch::full({frames.num_frames()}, std::numeric_limits<float>::quiet_NaN());
  struct PassResult {
    torch::Tensor where, cost_raw, cost_hat, phase, progress;
  };
  const size_t num_passes = (chunks.size() + chunks_per_pass - 1) / chunks_per_pass;
  std::vector<PassResult> passes(num_passes);
  auto run_pass = [&](size_t pass) {
    const size_t i = pass * chunks_per_pass;
    std::vector<FrameChunk> part(
        chunks.begin() + static_cast<std::ptrdiff_t>(i),
        chunks.begin() + static_cast<std::ptrdiff_t>(std::min(chunks.size(), i + chunks_per_pass)));
    CriticBatch b = frames.batch(part, L, cfg.context_radius());
    torch::Tensor valid = b.valid.nonzero().squeeze(1);
    PassResult& r = passes[pass];
    r.where = b.frame.index_select(0, valid);
    if (cfg.fused_kernels) {
      // The native path computes the real centres alone, in valid's order.
      CriticOutput out = model->forward_labelling(b.input, valid);
      r.cost_raw = out.cost_raw;
      r.cost_hat = out.cost_hat;
      if (out.phase_log_probs.defined()) r.phase = out.phase_log_probs.argmax(1);
      if (out.progress.defined()) r.progress = out.progress;
      return;
    }
    CriticOutput out = model->forward(b.input);
    r.cost_raw = out.cost_raw.index_select(0, valid);
    r.cost_hat = out.cost_hat.index_select(0, valid);
    if (out.phase_log_probs.defined()) r.phase = out.phase_log_probs.index_select(0, valid).argmax(1);
    if (out.progress.defined()) r.progress = out.progress.index_select(0, valid);
  };
  const int threads = torch_threads();
  if (threads > 1 && num_passes > 1) {
    // Passes are independent: each runs whole on one thread of LibTorch's pool, with every
    // kernel inside it (GEMMs included) on that thread, and the threads take passes from a
    // shared counter. One synchronisation per call instead of one per operator: a thread the
    // scheduler preempts on a busy machine delays only its own pass, and the passes (so the
    // results, bit for bit) are the same for any number of threads.
    std::atomic<size_t> next{0};
    std::vector<std::exception_ptr> errors(static_cast<size_t>(threads));
    at::parallel_for(0, threads, 1, [&](int64_t begin, int64_t end) {
      for (int64_t worker = begin; worker < end; ++worker) {
        try {
          torch::NoGradGuard worker_no_grad;  // thread-local, as the caller's
          for (size_t pass = next++; pass < num_passes; pass = next++) run_pass(pass);
        } catch (...) {
          errors[static_cast<size_t>(worker)] = std::current_exception();
          next = num_passes;
        }
      }
    });
    for (const auto& e : errors) {
      if (e) std::rethrow_exception(e);
    }
  } else {
    for (size_t pass = 0; pass < num_passes; ++pass) run_pass(pass);
  }
  for (const PassResult& r : passes) {
    cost_raw.index_copy_(0, r.where, r.cost_raw);
    cost_hat.index_copy_(0, r.where, r.cost_hat);
    if (r.phase.defined()) phase.index_copy_(0, r.where, r.phase);
    if (r.progress.defined()) progress.index_copy_(0, r.where, r.progress);
  }
  auto raw_a = cost_raw.accessor<float, 1>();
  auto hat_a = cost_hat.accessor<float, 1>();
  auto ph_a = phase.accessor<int64_t, 1>();
  auto pr_a = progress.accessor<float, 1>();
  std::vector<CriticPrediction> result(episodes.size());
  for (int64_t e = 0; e < frames.num_episodes(); ++e) {
    CriticPrediction& p = result[static_cast<size_t>(e)];
    const int64_t task = frames.info(e).task_id;
    const int64_t T = frames.length(e), off = frames.offset(e);
    const auto& norm = impl_->cost_model.normalizer();
    for (int64_t t = 0; t < T; ++t) {
      const int64_t g = off + t;
      p.cost_raw_norm.push_back(raw_a[g]);
      p.cost_hat_norm.push_back(hat_a[g]);
      // Inverse map to return units. C_hat may leave [0,1] by the correction; the map is linear.
      p.cost_raw.push_back(norm.denormalize(task, raw_a[g]));
      p.cost_hat.push_back(norm.denormalize(task, hat_a[g]));
      p.phase_pred.push_back(static_cast<int16_t>(ph_a[g]));
      p.progress_pred.push_back(pr_a[g]);
    }
  }
  return result;
}

std::vector<CriticEpisodeResult> critic_episode_results(const Critic& critic,
                                                        const std::vector<const Episode*>& episodes,
                                                        const std::string& file) {
  std::vector<CriticPrediction> predictions = critic.predict(episodes, file);
  std::vector<CriticEpisodeResult> results;
  for (size_t i = 0; i < episodes.size(); ++i) {
    const Episode& e = *episodes[i];
    CriticEpisodeResult r;
    r.task_id = e.info.task_id;
    r.outcome = e.info.success ? 1 : 0;
    r.target = critic.cost_model().targets(e.info);
    r.cost_hat = predictions[i].cost_hat;
    r.cost_raw = predictions[i].cost_raw;
    r.phase = e.phase.size() == static_cast<size_t>(e.length())
                  ? e.phase
                  : std::vector<int16_t>(static_cast<size_t>(e.length()), -1);
    r.phase_pred = predictions[i].phase_pred;
    r.progress_pred = predictions[i].progress_pred;
    // The labels stage 1 trains on (as CriticFrames builds them).
    bool any_progress = e.progress.size() == r.phase.size() &&
                        std::any_of(e.progress.begin(), e.progress.end(), [](float v) { return std::isfinite(v); });
    r.progress_target = any_progress ? e.progress : progress_labels(r.phase, e.info.success, e.progress_external);
    results.push_back(std::move(r));
  }
  return results;
}

}  // namespace pace

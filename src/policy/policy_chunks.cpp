#include "policy/policy_chunks.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/error.h"

namespace pace {

PolicyChunks::PolicyChunks(const std::vector<const Episode*>& episodes, const nn::ObservationLayout& layout,
                           int64_t chunk_len, int64_t instruction_vocab, int64_t max_words,
                           const std::map<std::string, std::vector<int16_t>>& conditions, const std::string& file)
    : layout_(layout), chunk_len_(chunk_len) {
  if (episodes.empty()) throw Error("no episodes to train the policy on", {file, "", ""});
  if (chunk_len <= 0) throw Error("chunk_len must be positive", {file, "", "chunk_len"});
  std::vector<int64_t> offsets;
  std::map<int64_t, int64_t> dense_task;
  for (const Episode* e : episodes) {
    offsets.push_back(total_);
    total_ += e->length();
    if (!dense_task.count(e->info.task_id)) {
      dense_task[e->info.task_id] = static_cast<int64_t>(task_ids_.size());
      task_ids_.push_back(e->info.task_id);
    }
  }
  const int64_t E = static_cast<int64_t>(episodes.size());

  // Observations and actions: one contiguous block per key, one memcpy per episode.
  for (const auto& k : layout_.keys) {
    std::vector<int64_t> shape{total_};
    shape.insert(shape.end(), k.shape.begin(), k.shape.end());
    torch::Tensor table = torch::empty(shape, k.is_image ? torch::kUInt8 : torch::kFloat32);
    const size_t elem = k.is_image ? 1 : sizeof(float);
    const int64_t row = table.numel() / std::max<int64_t>(total_, 1);
    for (int64_t i = 0; i < E; ++i) {
      const Episode& e = *episodes[static_cast<size_t>(i)];
      const std::vector<int64_t>* got = nullptr;
      const void* src = nullptr;
      if (k.is_image) {
        auto it = e.image_obs.find(k.key);
        if (it != e.image_obs.end()) got = &it->second.shape, src = it->second.values.data();
      } else {
        auto it = e.float_obs.find(k.key);
        if (it != e.float_obs.end()) got = &it->second.shape, src = it->second.values.data();
      }
      if (!got) throw Error("episode lacks an observation key the policy reads", {file, e.info.name, "obs/" + k.key});
      std::vector<int64_t> expect{e.length()};
      expect.insert(expect.end(), k.shape.begin(), k.shape.end());
      if (*got != expect) {
        throw Error("observation shape " + shape_to_string(*got) + " does not match the policy's " + shape_to_string(expect),
                    {file, e.info.name, "obs/" + k.key});
      }
      std::memcpy(static_cast<char*>(table.data_ptr()) + offsets[static_cast<size_t>(i)] * row * elem, src,
                  static_cast<size_t>(e.length() * row) * elem);
    }
    obs_[k.key] = table;
  }
  actions_ = torch::empty({total_, kActionDim}, torch::kFloat32);
  std::vector<int64_t> last(static_cast<size_t>(total_)), episode(static_cast<size_t>(total_)),
      task(static_cast<size_t>(total_));
  std::vector<int64_t> condition(static_cast<size_t>(total_), 0);
  std::vector<uint8_t> demo(static_cast<size_t>(total_), 0), success(static_cast<size_t>(total_), 0);
  for (int64_t i = 0; i < E; ++i) {
    const Episode& e = *episodes[static_cast<size_t>(i)];
    const int64_t off = offsets[static_cast<size_t>(i)];
    const int64_t T = e.length();
    if (e.actions.shape != std::vector<int64_t>{T, kActionDim}) {
      throw Error("actions must be [T, 7], got " + shape_to_string(e.actions.shape), {file, e.info.name, "actions"});
    }
    std::memcpy(actions_.data_ptr<float>() + off * kActionDim, e.actions.values.data(),
                static_cast<size_t>(T * kActionDim) * sizeof(float));
    const std::vector<int16_t>* cond = nullptr;
    if (!conditions.empty()) {
      auto it = conditions.find(e.info.name);
      if (it == conditions.end()) throw Error("labels have no condition column for this demo", {file, e.info.name, "condition"});
      if (static_cast<int64_t>(it->second.size()) != T) {
        throw Error("condition has " + std::to_string(it->second.size()) + " frames, the demo " + std::to_string(T),
                    {file, e.info.name, "condition"});
      }
      cond = &it->second;
    }
    for (int64_t t = 0; t < T; ++t) {
      const size_t g = static_cast<size_t>(off + t);
      last[g] = off + T - 1;
      episode[g] = i;
      task[g] = dense_task.at(e.info.task_id);
      demo[g] = e.info.source == EpisodeSource::kDemo ? 1 : 0;
      success[g] = (demo[g] != 0 || e.info.success) ? 1 : 0;
      if (cond) {
        const int16_t c = (*cond)[static_cast<size_t>(t)];
        if (c < 0 || c > 2) {
          throw Error("condition " + std::to_string(c) + " at frame " + std::to_string(t) + " is not 0, 1 or 2",
                      {file, e.info.name, "condition"});
        }
        condition[g] = c;
      }
    }
  }
  last_frame_ = torch::tensor(last, torch::kInt64);
  episode_of_frame_ = torch::tensor(episode, torch::kInt64);
  task_ = torch::tensor(task, torch::kInt64);
  condition_ = torch::tensor(condition, torch::kInt64);
  demo_ = torch::from_blob(demo.data(), {total_}, torch::kUInt8).to(torch::kBool);
  success_ = torch::from_blob(success.data(), {total_}, torch::kUInt8).to(torch::kBool);

  if (layout_.instruction) {
    instruction_table_ = torch::zeros({E, max_words}, torch::kInt64);
    for (int64_t i = 0; i < E; ++i) {
      std::vector<int64_t> ids =
          nn::instruction_word_ids(episodes[static_cast<size_t>(i)]->info.instruction, instruction_vocab, max_words);
      instruction_table_[i].copy_(torch::tensor(ids, torch::kInt64));
    }
  }
}

int64_t PolicyChunks::count_condition(int64_t condition) const { return (condition_ == condition).sum().item<int64_t>(); }

nn::ObsBatch PolicyChunks::observations(const torch::Tensor& frames) const {
  nn::ObsBatch obs;
  for (const auto& [key, table] : obs_) obs.obs[key] = table.index_select(0, frames);
  if (layout_.instruction) {
    obs.instruction_words = instruction_table_.index_select(0, episode_of_frame_.index_select(0, frames));
  }
  return obs;
}

namespace {
// The frames of a batch as indices into the tables, each checked against the table's size.
std::vector<int64_t> frame_indices(const torch::Tensor& frames, int64_t total) {
  const torch::Tensor f = frames.to(torch::kInt64).contiguous();
  std::vector<int64_t> out(f.data_ptr<int64_t>(), f.data_ptr<int64_t>() + f.numel());
  for (int64_t g : out) {
    if (g < 0 || g >= total)
      throw Error("frame " + std::to_string(g) + " is outside the " + std::to_string(total) + " chunks");
  }
  return out;
}

// The rows `index` of a [N_total] table, as index_select gives them (one loop: these run once
// per shard and step, where a LibTorch operator's fixed cost is most of the work).
template <class T>
torch::Tensor gather(const torch::Tensor& table, const std::vector<int64_t>& index) {
  torch::Tensor out = torch::empty({static_cast<int64_t>(index.size())}, table.options());
  const T* src = table.data_ptr<T>();
  T* dst = out.data_ptr<T>();
  for (size_t i = 0; i < index.size(); ++i) dst[i] = src[index[i]];
  return out;
}

void gather_labels(const torch::Tensor& condition, const torch::Tensor& task, const torch::Tensor& demo,
                   const torch::Tensor& success, const std::vector<int64_t>& index, torch::Tensor& condition_out,
                   torch::Tensor& task_out, torch::Tensor& demo_out, torch::Tensor& success_out) {
  condition_out = gather<int64_t>(condition, index);
  task_out = gather<int64_t>(task, index);
  demo_out = gather<bool>(demo, index);
  success_out = gather<bool>(success, index);
}
}  // namespace

PolicyBatch PolicyChunks::batch(const torch::Tensor& frames) const {
  const std::vector<int64_t> index = frame_indices(frames, total_);  // checked before any table is read
  PolicyBatch b;
  b.obs = observations(frames);
  const auto n = static_cast<int64_t>(index.size());
  // Step k of the chunk at frame g is frame min(g + k, last): the last action repeats; the
  // mask is 1 for the steps up to the episode's last frame.
  b.mask = torch::empty({n, chunk_len_}, torch::kFloat32);
  b.actions = torch::empty({n, chunk_len_, kActionDim}, torch::kFloat32);
  const int64_t* last = last_frame_.data_ptr<int64_t>();
  const float* actions = actions_.data_ptr<float>();
  float *mask = b.mask.data_ptr<float>(), *out = b.actions.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    const int64_t g = index[static_cast<size_t>(i)], end = last[g];
    for (int64_t k = 0; k < chunk_len_; ++k) {
      mask[i * chunk_len_ + k] = g + k <= end ? 1.0f : 0.0f;
      std::memcpy(out + (i * chunk_len_ + k) * kActionDim, actions + std::min(g + k, end) * kActionDim,
                  sizeof(float) * kActionDim);
    }
  }
  gather_labels(condition_, task_, demo_, success_, index, b.condition, b.task, b.demo, b.success);
  return b;
}

BatchShard PolicyChunks::shard(const torch::Tensor& frames, int64_t begin, int64_t end) const {
  BatchShard s;
  gather_labels(condition_, task_, demo_, success_, frame_indices(frames, total_), s.condition, s.task, s.demo,
                s.success);
  s.row_begin = begin;
  s.row_end = end;
  return s;
}

std::map<std::string, torch::Tensor> PolicyChunks::vector_obs() const {
  std::map<std::string, torch::Tensor> out;
  for (const auto& k : layout_.keys) {
    if (!k.is_image) out[k.key] = obs_.at(k.key);
  }
  return out;
}

ChunkStartSampler::ChunkStartSampler(const PolicyChunks& chunks, int64_t batch_size, double demo_fraction,
                                     uint64_t seed, int64_t unconditional_batch, bool successes_only)
    : rng_(Rng(seed).split(1)) {
  add_main_groups(chunks, batch_size, demo_fraction);
  if (unconditional_batch <= 0) return;
  const int64_t n = chunks.num_frames();
  torch::Tensor take = successes_only ? chunks.success().to(torch::kUInt8).contiguous()
                                      : torch::ones({n}, torch::kUInt8);
  const uint8_t* t = take.data_ptr<uint8_t>();
  std::vector<int64_t> frames;
  for (int64_t i = 0; i < n; ++i) {
    if (t[i]) frames.push_back(i);
  }
  // No successful frame (a data set of failures alone): the term has no batch of its own, and
  // objective_loss finds no successful row in the shared one either (its weight is then 0).
  if (frames.empty()) return;
  unconditional_only_ = std::min<int64_t>(unconditional_batch, static_cast<int64_t>(frames.size()));
  add_group(std::move(frames), unconditional_only_);
}

void ChunkStartSampler::add_main_groups(const PolicyChunks& chunks, int64_t batch_size, double demo_fraction) {
  const int64_t n = chunks.num_frames();
  std::vector<int64_t> demo, other;
  if (demo_fraction > 0.0) {
    torch::Tensor is_demo = chunks.demo().to(torch::kUInt8).contiguous();
    const uint8_t* d = is_demo.data_ptr<uint8_t>();
    for (int64_t i = 0; i < n; ++i) (d[i] ? demo : other).push_back(i);
  }
  if (demo.empty() || other.empty()) {
    std::vector<int64_t> all(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) all[static_cast<size_t>(i)] = i;
    add_group(std::move(all), std::min<int64_t>(n, batch_size));
    return;
  }
  const int64_t want = std::clamp<int64_t>(std::llround(demo_fraction * static_cast<double>(batch_size)), 1,
                                           std::max<int64_t>(batch_size - 1, 1));
  const int64_t from_demo = std::min<int64_t>(want, static_cast<int64_t>(demo.size()));
  const int64_t from_other =
      std::max<int64_t>(std::min<int64_t>(batch_size - want, static_cast<int64_t>(other.size())), 1);
  add_group(std::move(demo), from_demo);
  add_group(std::move(other), from_other);
}

void ChunkStartSampler::add_group(std::vector<int64_t> frames, int64_t per_batch) {
  Group g;
  g.per_batch = static_cast<size_t>(per_batch);
  g.cursor = frames.size();  // forces a shuffle before the first batch
  g.order = std::move(frames);
  groups_.push_back(std::move(g));
}

torch::Tensor ChunkStartSampler::next() {
  std::vector<int64_t> starts;
  for (auto& g : groups_) {
    if (g.cursor + g.per_batch > g.order.size()) {
      rng_.shuffle(g.order);
      g.cursor = 0;
    }
    starts.insert(starts.end(), g.order.begin() + static_cast<std::ptrdiff_t>(g.cursor),
                  g.order.begin() + static_cast<std::ptrdiff_t>(g.cursor + g.per_batch));
    g.cursor += g.per_batch;
  }
  return torch::tensor(starts, torch::kInt64);
}

std::vector<int64_t> ChunkStartSampler::per_batch() const {
  std::vector<int64_t> out;
  for (const auto& g : groups_) out.push_back(static_cast<int64_t>(g.per_batch));
  return out;
}

}  // namespace pace

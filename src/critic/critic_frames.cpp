#include "critic/critic_frames.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "core/error.h"
#include "targets/phase_progress.h"

namespace pace {

CriticFrames::CriticFrames(const std::vector<const Episode*>& episodes, const nn::ObservationLayout& layout,
                           const RemainingCostModel& cost_model, const std::map<int64_t, int64_t>& head_of_task,
                           const CriticConfig& config, const std::string& file)
    : layout_(layout) {
  if (episodes.empty()) throw Error("no episodes for the critic", {file, "", ""});
  for (const Episode* e : episodes) {
    if (!head_of_task.count(e->info.task_id)) {
      throw Error("task_id " + std::to_string(e->info.task_id) + " is not one of the critic's tasks",
                  {file, e->info.name, "task_id"});
    }
    infos_.push_back(e->info);
    offsets_vec_.push_back(total_);
    lengths_vec_.push_back(e->length());
    total_ += e->length();
  }
  const int64_t E = static_cast<int64_t>(episodes.size());
  lengths_ = torch::tensor(lengths_vec_, torch::kInt64);
  offsets_ = torch::tensor(offsets_vec_, torch::kInt64);

  // Observations: one contiguous block per key, each episode copied in with one memcpy.
  for (const auto& k : layout_.keys) {
    std::vector<int64_t> shape{total_};
    shape.insert(shape.end(), k.shape.begin(), k.shape.end());
    torch::Tensor table = torch::empty(shape, k.is_image ? torch::kUInt8 : torch::kFloat32);
    const int64_t row = table.numel() / std::max<int64_t>(total_, 1);
    for (int64_t i = 0; i < E; ++i) {
      const Episode& e = *episodes[static_cast<size_t>(i)];
      const std::vector<int64_t>* got = nullptr;
      const void* src = nullptr;
      size_t bytes = 0;
      if (k.is_image) {
        auto it = e.image_obs.find(k.key);
        if (it != e.image_obs.end()) {
          got = &it->second.shape;
          src = it->second.values.data();
          bytes = it->second.values.size();
        }
      } else {
        auto it = e.float_obs.find(k.key);
        if (it != e.float_obs.end()) {
          got = &it->second.shape;
          src = it->second.values.data();
          bytes = it->second.values.size() * sizeof(float);
        }
      }
      if (!got) throw Error("episode lacks an observation key the critic reads", {file, e.info.name, "obs/" + k.key});
      std::vector<int64_t> expect{e.length()};
      expect.insert(expect.end(), k.shape.begin(), k.shape.end());
      if (*got != expect) {
        throw Error(
            "observation shape " + shape_to_string(*got) + " does not match the critic's " + shape_to_string(expect),
            {file, e.info.name, "obs/" + k.key});
      }
      const size_t elem = k.is_image ? 1 : sizeof(float);
      std::memcpy(static_cast<char*>(table.data_ptr()) + offsets_vec_[static_cast<size_t>(i)] * row * elem, src, bytes);
    }
    obs_[k.key] = table;
  }

  // Instruction words: one row per episode; frames point at their episode's row.
  if (layout_.instruction) {
    instruction_table_ = torch::zeros({E, config.encoder.max_words}, torch::kInt64);
    for (int64_t i = 0; i < E; ++i) {
      std::vector<int64_t> ids = nn::instruction_word_ids(episodes[static_cast<size_t>(i)]->info.instruction,
                                                          config.encoder.instruction_vocab, config.encoder.max_words);
      instruction_table_[i].copy_(torch::tensor(ids, torch::kInt64));
    }
    instruction_of_frame_ = torch::repeat_interleave(torch::arange(E, torch::kInt64), lengths_);
  }

  // Labels: eq (2) targets, phases, progress, task heads.
  std::vector<float> cost(static_cast<size_t>(total_)), progress(static_cast<size_t>(total_));
  std::vector<int64_t> phase(static_cast<size_t>(total_)), head(static_cast<size_t>(total_));
  for (int64_t i = 0; i < E; ++i) {
    const Episode& e = *episodes[static_cast<size_t>(i)];
    const size_t off = static_cast<size_t>(offsets_vec_[static_cast<size_t>(i)]);
    const size_t T = static_cast<size_t>(e.length());
    std::vector<double> y = cost_model.targets_norm(e.info);
    std::vector<int16_t> ph = e.phase.size() == T ? e.phase : std::vector<int16_t>(T, -1);
    std::vector<float> pr = e.progress;
    bool any_progress = pr.size() == T && std::any_of(pr.begin(), pr.end(), [](float v) { return std::isfinite(v); });
    if (!any_progress) pr = progress_labels(ph, e.info.success, e.progress_external);
    const int64_t h = head_of_task.at(e.info.task_id);
    for (size_t t = 0; t < T; ++t) {
      cost[off + t] = static_cast<float>(y[t]);
      phase[off + t] = ph[t];
      progress[off + t] = pr[t];
      head[off + t] = h;
    }
  }
  cost_norm_ = torch::tensor(cost, torch::kFloat32);
  progress_ = torch::tensor(progress, torch::kFloat32);
  phase_ = torch::tensor(phase, torch::kInt64);
  head_ = torch::tensor(head, torch::kInt64);

  std::vector<float> max_cost(head_of_task.size(), 1.0f);
  for (const auto& [task, h] : head_of_task) {
    if (cost_model.normalizer().has_task(task))
      max_cost[static_cast<size_t>(h)] = static_cast<float>(cost_model.normalizer().max_cost(task));
  }
  max_cost_by_head_ = torch::tensor(max_cost, torch::kFloat32);
}

std::vector<FrameChunk> CriticFrames::chunks_of(int64_t episode, int64_t chunk_len, int64_t shift) const {
  std::vector<FrameChunk> chunks;
  for (int64_t start = -shift; start < length(episode); start += chunk_len) chunks.push_back({episode, start});
  return chunks;
}

CriticBatch CriticFrames::batch(const std::vector<FrameChunk>& chunks, int64_t chunk_len, int64_t context) const {
  const int64_t C = static_cast<int64_t>(chunks.size());
  const int64_t S = chunk_len + 2 * context;
  std::vector<int64_t> ep(static_cast<size_t>(C)), start(static_cast<size_t>(C));
  for (int64_t c = 0; c < C; ++c) {
    ep[static_cast<size_t>(c)] = chunks[static_cast<size_t>(c)].episode;
    start[static_cast<size_t>(c)] = chunks[static_cast<size_t>(c)].start;
  }
  torch::Tensor ep_t = torch::tensor(ep, torch::kInt64);
  torch::Tensor len = lengths_.index_select(0, ep_t).unsqueeze(1);  // [C, 1]
  torch::Tensor off = offsets_.index_select(0, ep_t).unsqueeze(1);
  torch::Tensor pos = torch::tensor(start, torch::kInt64).unsqueeze(1) +
                      torch::arange(-context, chunk_len + context, torch::kInt64).unsqueeze(0);
  torch::Tensor outside = (pos < 0).logical_or(pos >= len);  // [C, S]
  // Clamping repeats the edge frame: its motion difference is zero and TempEnc masks it.
  torch::Tensor clamped = torch::minimum(torch::maximum(pos, torch::zeros_like(pos)), len - 1);
  torch::Tensor global = (off + clamped).reshape({-1});  // [C*S]

  CriticBatch b;
  b.input.chunks = C;
  b.input.chunk_len = chunk_len;
  b.input.context = context;
  b.input.outside = outside;
  for (const auto& [key, table] : obs_) b.input.frames.obs[key] = table.index_select(0, global);
  if (layout_.instruction) {
    b.input.frames.instruction_words =
        instruction_table_.index_select(0, instruction_of_frame_.index_select(0, global));
  }
  torch::Tensor centre = (off + clamped).narrow(1, context, chunk_len).reshape({-1});
  b.frame = centre;
  b.valid = outside.narrow(1, context, chunk_len).logical_not().reshape({-1});
  b.input.head = head_.index_select(0, centre);
  b.cost_norm = cost_norm_.index_select(0, centre);
  b.phase = phase_.index_select(0, centre);
  b.progress = progress_.index_select(0, centre);
  (void)S;
  return b;
}

CriticBatch slice_chunks(const CriticBatch& batch, int64_t begin, int64_t end) {
  const int64_t n = end - begin, L = batch.input.chunk_len, S = L + 2 * batch.input.context;
  CriticBatch b;
  b.input.chunks = n;
  b.input.chunk_len = L;
  b.input.context = batch.input.context;
  b.input.outside = batch.input.outside.narrow(0, begin, n);
  for (const auto& [key, rows] : batch.input.frames.obs) b.input.frames.obs[key] = rows.narrow(0, begin * S, n * S);
  if (batch.input.frames.instruction_words.defined())
    b.input.frames.instruction_words = batch.input.frames.instruction_words.narrow(0, begin * S, n * S);
  b.input.head = batch.input.head.narrow(0, begin * L, n * L);
  b.valid = batch.valid.narrow(0, begin * L, n * L);
  b.frame = batch.frame.narrow(0, begin * L, n * L);
  b.cost_norm = batch.cost_norm.narrow(0, begin * L, n * L);
  b.phase = batch.phase.narrow(0, begin * L, n * L);
  b.progress = batch.progress.narrow(0, begin * L, n * L);
  return b;
}

std::map<std::string, torch::Tensor> CriticFrames::vector_obs(const std::vector<int64_t>& episodes) const {
  std::vector<torch::Tensor> index_parts;
  for (int64_t e : episodes) index_parts.push_back(torch::arange(offset(e), offset(e) + length(e), torch::kInt64));
  torch::Tensor index = torch::cat(index_parts);
  std::map<std::string, torch::Tensor> out;
  for (const auto& k : layout_.keys) {
    if (!k.is_image) out[k.key] = obs_.at(k.key).index_select(0, index);
  }
  return out;
}

}  // namespace pace

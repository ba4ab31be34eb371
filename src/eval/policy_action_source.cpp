#include "eval/policy_action_source.h"

#include <algorithm>
#include <cstring>

#include "core/error.h"
#include "core/rng.h"
#include "nn/observation_layout.h"

namespace pace::eval {

namespace {
// The Observation field of a camera key.
const std::vector<uint8_t>& camera_frame(const sim::Observation& obs, const std::string& key) {
  return key == kObsAgentviewRgb ? obs.agentview_rgb : obs.eye_in_hand_rgb;
}
bool renders(const sim::EnvOptions& options, const std::string& key) {
  return key == kObsAgentviewRgb ? options.agentview_rgb : key == kObsEyeInHandRgb && options.eye_in_hand_rgb;
}
}  // namespace

std::vector<ObsKeyInfo> env_observation_keys(const sim::EnvOptions& options, const nn::VisualFeatureEncoder* encoder) {
  std::vector<ObsKeyInfo> keys;
  const int64_t s = options.image_size;
  if (options.state) {
    keys.push_back({kObsState, {sim::kStateSize}, false});
    keys.push_back({kObsProprio, {sim::kProprioSize}, false});
  }
  if (options.agentview_rgb) keys.push_back({kObsAgentviewRgb, {s, s, 3}, true});
  if (options.eye_in_hand_rgb) keys.push_back({kObsEyeInHandRgb, {s, s, 3}, true});
  if (encoder && renders(options, encoder->config().image_key) && options.image_size == encoder->image_size()) {
    keys.push_back({kObsFeatures, {encoder->config().feature_dim}, false});
  }
  return keys;
}

void check_policy_runs_on(const Policy& policy, const sim::EnvOptions& options, const std::string& checkpoint,
                          const nn::VisualFeatureEncoder* encoder) {
  if (policy.config().action_dim != sim::kActionSize) {
    throw Error("the policy acts in " + std::to_string(policy.config().action_dim) + "-D but the benchmark takes " +
                    std::to_string(sim::kActionSize) + "-D actions",
                {checkpoint, "", "action_dim"});
  }
  const std::vector<ObsKeyInfo> produced = env_observation_keys(options, encoder);
  for (const ObsKeyInfo& need : policy.layout().keys) {
    auto it = std::find_if(produced.begin(), produced.end(), [&](const ObsKeyInfo& k) { return k.key == need.key; });
    const std::string what = "the policy reads obs/" + need.key + " " + shape_to_string(need.shape);
    if (it == produced.end()) {
      if (need.key == kObsAgentviewRgb || need.key == kObsEyeInHandRgb) {
        throw Error(what + " but the environments render no images (run with --obs rgb or state+rgb, --image-size " +
                        std::to_string(need.shape.empty() ? 0 : need.shape[0]) + ")",
                    {checkpoint, "", need.key});
      }
      if (need.key == kObsState || need.key == kObsProprio) {
        throw Error(what + " but the environments produce images only (run with --obs state or state+rgb)",
                    {checkpoint, "", need.key});
      }
      if (need.key == kObsFeatures) {
        throw Error(what + ": give the frozen visual encoder that makes them (--encoder" +
                        std::string(encoder ? ", whose camera the environments must render at its size" : "") + ")",
                    {checkpoint, "", need.key});
      }
      throw Error(what + ", which the benchmark does not produce", {checkpoint, "", need.key});
    }
    if (it->shape != need.shape) {
      throw Error(what + " but the environments produce " + shape_to_string(it->shape) +
                      (need.is_image ? " (set --image-size to match)" : ""),
                  {checkpoint, "", need.key});
    }
  }
  // Anything the checks above do not cover (e.g. a float key stored as an image).
  nn::check_observation_layout(policy.layout(), produced, {checkpoint, "", ""});
}

sim::EnvOptions env_options_from_text(const std::string& obs, int image_size, const Policy* policy,
                                      const nn::VisualFeatureEncoder* encoder) {
  int policy_image_size = 0;
  if (policy) {
    for (const ObsKeyInfo& k : policy->layout().keys) {
      if (k.is_image && !k.shape.empty()) policy_image_size = static_cast<int>(k.shape[0]);
    }
  }
  sim::EnvOptions o;
  o.image_size = image_size > 0 ? image_size : (policy_image_size > 0 ? policy_image_size : 64);
  if (obs == "auto") {
    if (policy) {
      const nn::ObservationLayout& layout = policy->layout();
      o.state = layout.has(kObsState) || layout.has(kObsProprio);
      o.agentview_rgb = layout.has(kObsAgentviewRgb);
      o.eye_in_hand_rgb = layout.has(kObsEyeInHandRgb);
      if (encoder && layout.has(kObsFeatures)) {
        o.agentview_rgb = o.agentview_rgb || encoder->config().image_key == kObsAgentviewRgb;
        o.eye_in_hand_rgb = o.eye_in_hand_rgb || encoder->config().image_key == kObsEyeInHandRgb;
        if (image_size <= 0 && policy_image_size == 0) o.image_size = static_cast<int>(encoder->image_size());
      }
    }
  } else if (obs == "state") {
    o.state = true;
  } else if (obs == "rgb" || obs == "state+rgb") {
    o.state = obs == "state+rgb";
    o.agentview_rgb = o.eye_in_hand_rgb = true;
  } else {
    throw Error("--obs must be auto, state, rgb or state+rgb, got '" + obs + "'", {"", "", "--obs"});
  }
  if (o.image_size < 8 || o.image_size > 128) throw Error("--image-size must be in 8..128", {"", "", "--image-size"});
  return o;
}

PolicyActionSource::PolicyActionSource(std::shared_ptr<const Policy> policy, const GuidanceRule& rule,
                                       std::vector<const sim::Env*> envs, const std::string& checkpoint,
                                       RolloutNoise noise, std::shared_ptr<const nn::VisualFeatureEncoder> encoder)
    : policy_(std::move(policy)),
      rule_(rule),
      noise_(noise),
      envs_(std::move(envs)),
      checkpoint_(checkpoint),
      encoder_(std::move(encoder)) {
  if (!policy_) throw Error("no policy given to the rollout action source", {checkpoint_, "", ""});
  if (envs_.empty()) throw Error("no environment given to the rollout action source", {checkpoint_, "", ""});
  check_guidance_supported(policy_->trained(), rule_, checkpoint_);
  check_policy_runs_on(*policy_, envs_.front()->options(), checkpoint_, encoder_.get());
  chunk_len_ = policy_->config().chunk_len;
  // A chunk cannot be executed past its end; execute_steps <= chunk_len is the config's rule.
  replan_steps_ = std::clamp(policy_->config().execute_steps, 1, chunk_len_);
  slots_.resize(envs_.size());

  // The pseudo-episode: one frame per replanning slot, only the keys the policy reads.
  const sim::Env& env = *envs_.front();
  batch_.info.name = "rollout";
  batch_.info.task_id = env.task_id();
  batch_.info.task_name = env.task().name();
  batch_.info.instruction = env.task().instruction();
  batch_.info.source = EpisodeSource::kRollout;
  batch_.info.step_limit = env.task().step_limit();
  batch_.info.num_phases = env.task().num_phases();
  for (const ObsKeyInfo& k : policy_->layout().keys) {
    std::vector<int64_t> shape{0};
    shape.insert(shape.end(), k.shape.begin(), k.shape.end());
    if (k.is_image) {
      batch_.image_obs[k.key] = NdArray<uint8_t>(shape);
    } else {
      batch_.float_obs[k.key] = NdArray<float>(shape);
    }
  }
}

void PolicyActionSource::begin_episode(size_t slot, const sim::EpisodeStart& start) {
  if (slot >= slots_.size()) throw Error("slot " + std::to_string(slot) + " is outside the vector env", {checkpoint_, "", ""});
  if (start.task_id != batch_.info.task_id) {
    throw Error("slot " + std::to_string(slot) + " starts task " + std::to_string(start.task_id) +
                    " but this source runs task " + std::to_string(batch_.info.task_id),
                {checkpoint_, "", ""});
  }
  Slot& s = slots_[slot];
  s.started = true;
  s.seed = start.seed;
  s.step = 0;
  s.start_step = start.start_step;
  s.cursor = 0;
  s.chunk.clear();
}

uint64_t PolicyActionSource::batch_seed(const std::vector<size_t>& replan_slots) const {
  uint64_t h = Rng::mix(0x50414345ULL);  // "PACE"
  for (size_t slot : replan_slots) {
    h = Rng::mix(h ^ slots_[slot].seed);
    h = Rng::mix(h ^ static_cast<uint64_t>(slots_[slot].step));
  }
  return h >> 1;
}

uint64_t PolicyActionSource::row_seed(size_t slot) const {
  const Slot& s = slots_[slot];
  return Rng::mix(Rng::mix(0x524F57ULL ^ s.seed) ^ static_cast<uint64_t>(s.start_step + s.step)) >> 1;  // "ROW"
}

namespace {
// Copies one observation field into row `row` of a [N, ...] array.
template <class T>
void put_row(NdArray<T>& array, int64_t row, const std::vector<T>& values, const std::string& key) {
  if (static_cast<int64_t>(values.size()) != array.row_size()) {
    throw Error("observation " + key + " has " + std::to_string(values.size()) + " values, the policy reads " +
                    std::to_string(array.row_size()),
                {"", "", key});
  }
  std::memcpy(array.row(row), values.data(), values.size() * sizeof(T));
}
}  // namespace

void PolicyActionSource::act(const std::vector<size_t>& slots, const std::vector<const sim::Observation*>& observations,
                             std::vector<float>& actions) {
  if (slots.size() != observations.size()) throw Error("act: slots and observations differ in number");
  std::vector<size_t> replan;  // indices into `slots`
  for (size_t i = 0; i < slots.size(); ++i) {
    if (slots[i] >= slots_.size() || !slots_[slots[i]].started) {
      throw Error("act on slot " + std::to_string(slots[i]) + " before begin_episode", {checkpoint_, "", ""});
    }
    const Slot& s = slots_[slots[i]];
    if (s.chunk.empty() || s.cursor >= replan_steps_) replan.push_back(i);
  }

  if (!replan.empty()) {
    const int64_t n = static_cast<int64_t>(replan.size());
    batch_.info.num_samples = n;
    batch_.actions = NdArray<float>({n, kActionDim}, 0.0f);  // unused by sampling, required by the layout
    for (auto& [key, array] : batch_.float_obs) {
      array.shape[0] = n;
      array.values.resize(static_cast<size_t>(n * array.row_size()));
    }
    for (auto& [key, array] : batch_.image_obs) {
      array.shape[0] = n;
      array.values.resize(static_cast<size_t>(n * array.row_size()));
    }
    std::vector<int64_t> frames(static_cast<size_t>(n));
    std::vector<size_t> replan_slots;
    for (int64_t r = 0; r < n; ++r) {
      const sim::Observation& obs = *observations[replan[static_cast<size_t>(r)]];
      frames[static_cast<size_t>(r)] = r;
      replan_slots.push_back(slots[replan[static_cast<size_t>(r)]]);
      for (auto& [key, array] : batch_.float_obs) {
        if (key != kObsFeatures) put_row(array, r, key == kObsState ? obs.state : obs.proprio, key);
      }
      for (auto& [key, array] : batch_.image_obs) put_row(array, r, camera_frame(obs, key), key);
    }
    // obs/features: the encoder's, of the replanning rows' frames of its camera.
    if (auto it = batch_.float_obs.find(kObsFeatures); it != batch_.float_obs.end()) {
      const std::string& camera = encoder_->config().image_key;
      const int64_t size = encoder_->image_size();
      frames_ = NdArray<uint8_t>({n, size, size, 3});
      for (int64_t r = 0; r < n; ++r) {
        put_row(frames_, r, camera_frame(*observations[replan[static_cast<size_t>(r)]], camera), camera);
      }
      it->second = encoder_->encode(frames_, {checkpoint_, "", kObsFeatures});
    }
    std::vector<std::vector<float>> chunks;
    if (noise_ == RolloutNoise::kPerRow) {
      std::vector<uint64_t> seeds;
      for (size_t slot : replan_slots) seeds.push_back(row_seed(slot));
      chunks = policy_->act(batch_, frames, rule_, seeds);
    } else {
      chunks = policy_->act(batch_, frames, rule_, batch_seed(replan_slots));
    }
    ++policy_calls_;
    chunks_sampled_ += n;
    for (int64_t r = 0; r < n; ++r) {
      Slot& s = slots_[replan_slots[static_cast<size_t>(r)]];
      s.chunk = std::move(chunks[static_cast<size_t>(r)]);
      if (static_cast<int64_t>(s.chunk.size()) != static_cast<int64_t>(chunk_len_) * sim::kActionSize) {
        throw Error("the policy returned a chunk of " + std::to_string(s.chunk.size()) + " values, expected " +
                        std::to_string(chunk_len_ * sim::kActionSize),
                    {checkpoint_, "", ""});
      }
      s.cursor = 0;
    }
  }

  actions.resize(slots.size() * sim::kActionSize);
  for (size_t i = 0; i < slots.size(); ++i) {
    Slot& s = slots_[slots[i]];
    std::copy_n(s.chunk.begin() + static_cast<long>(s.cursor) * sim::kActionSize, sim::kActionSize,
                actions.begin() + static_cast<long>(i * sim::kActionSize));
    ++s.cursor;
    ++s.step;
  }
}

sim::ActionSourceFactory make_policy_action_source_factory(std::shared_ptr<const Policy> policy,
                                                           const GuidanceRule& rule, const std::string& checkpoint,
                                                           RolloutNoise noise,
                                                           std::shared_ptr<const nn::VisualFeatureEncoder> encoder) {
  if (!policy) throw Error("no policy given to the rollout action source", {checkpoint, "", ""});
  check_guidance_supported(policy->trained(), rule, checkpoint);
  return [policy, rule, checkpoint, noise, encoder](const std::vector<const sim::Env*>& envs)
             -> std::unique_ptr<sim::ActionSource> {
    return std::make_unique<PolicyActionSource>(policy, rule, envs, checkpoint, noise, encoder);
  };
}

PolicyRollouts policy_rollouts(std::shared_ptr<const Policy> policy, const GuidanceRule& rule,
                               const std::string& checkpoint, const std::string& obs, int image_size,
                               std::shared_ptr<const nn::VisualFeatureEncoder> encoder) {
  PolicyRollouts out;
  out.env = env_options_from_text(obs, image_size, policy.get(), encoder.get());
  check_policy_runs_on(*policy, out.env, checkpoint, encoder.get());
  out.factory = make_policy_action_source_factory(policy, rule, checkpoint, RolloutNoise::kBatch, encoder);
  return out;
}

}  // namespace pace::eval

#include "sim/episode_recorder.h"

#include "targets/phase_progress.h"

namespace pace::sim {

void EpisodeRecorder::begin(const Env& env, EpisodeSource source, int64_t seed) {
  episode_ = Episode{};
  EpisodeInfo& info = episode_.info;
  info.task_id = env.task_id();
  info.task_name = env.task().name();
  info.instruction = env.task().instruction();
  info.source = source;
  info.seed = seed;
  info.init_state = env.init_state();
  info.step_limit = env.task().step_limit();
  info.num_phases = env.task().num_phases();
  episode_.actions = NdArray<float>({0, kActionDim});
  const EnvOptions& o = env.options();
  if (o.state) {
    episode_.float_obs[kObsState] = NdArray<float>({0, kStateSize});
    episode_.float_obs[kObsProprio] = NdArray<float>({0, kProprioSize});
  }
  const int64_t s = o.image_size;
  if (o.agentview_rgb) episode_.image_obs[kObsAgentviewRgb] = NdArray<uint8_t>({0, s, s, 3});
  if (o.eye_in_hand_rgb) episode_.image_obs[kObsEyeInHandRgb] = NdArray<uint8_t>({0, s, s, 3});
}

void EpisodeRecorder::record(const Env& env, const float* action) {
  const Observation& obs = env.observation();
  episode_.actions.push_row(action);
  if (env.options().state) {
    episode_.float_obs[kObsState].push_row(obs.state.data());
    episode_.float_obs[kObsProprio].push_row(obs.proprio.data());
  }
  if (env.options().agentview_rgb) episode_.image_obs[kObsAgentviewRgb].push_row(obs.agentview_rgb.data());
  if (env.options().eye_in_hand_rgb) episode_.image_obs[kObsEyeInHandRgb].push_row(obs.eye_in_hand_rgb.data());
  episode_.phase.push_back(static_cast<int16_t>(env.phase()));
  episode_.progress_external.push_back(env.phase_progress());
}

Episode EpisodeRecorder::finish(const Env& env) {
  episode_.info.success = env.success();
  episode_.info.num_samples = episode_.actions.rows();
  episode_.progress = progress_labels(episode_.phase, episode_.info.success, episode_.progress_external);
  return std::move(episode_);
}

}  // namespace pace::sim

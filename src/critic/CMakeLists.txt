# Torch-free parts (configuration, metrics) build with the fast library; the model, the
# batches, the trainer and the checkpointed Critic with LibTorch.
target_sources(pace_base PRIVATE
  critic_config.cpp
  critic_metrics.cpp)
target_sources(pace_learning PRIVATE
  critic.cpp
  critic_frames.cpp
  critic_trainer.cpp
  glc_critic.cpp
  sharded_critic_results.cpp)

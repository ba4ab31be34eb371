# Torch-free: exact statistics.
target_sources(pace_base PRIVATE
  statistics.cpp)
# Torch-free too: rollouts of a trained Policy (through its torch-free interface) and their scores.
target_sources(pace_base PRIVATE
  credit_eval.cpp
  policy_action_source.cpp
  rollout_videos.cpp
  rollout_evaluation.cpp)
# Torch-free: gnuplot pictures (the run report, src/report/, draws with them).
target_sources(pace_base PRIVATE
  plots.cpp)
# Collection across the ranks of a data-parallel group: the group runs on LibTorch's c10d.
target_sources(pace_learning PRIVATE
  sharded_rollouts.cpp)

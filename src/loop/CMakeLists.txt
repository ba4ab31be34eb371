# The iterative loop. Config, method registry and run-folder layout are torch-free; the runner calls the
# critic and the policy (learning code), so it builds with pace_learning.
target_sources(pace_base PRIVATE
  loop_config.cpp
  machine_record.cpp
  methods.cpp
  run_folder.cpp)
# `pace study` reaches the loop through its torch-free header: no LibTorch here either.
target_sources(pace_base PRIVATE
  study.cpp)
target_sources(pace_learning PRIVATE
  loop.cpp
  pretrain.cpp
  rank_sync.cpp)

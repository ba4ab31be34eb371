# The iterative loop. Config and evaluation records are torch-free; the runner calls the
# critic and the policy (learning code), so it builds with pace_learning.
target_sources(pace_base PRIVATE
  loop_config.cpp
  loop_eval.cpp)
target_sources(pace_learning PRIVATE
  loop.cpp
  pretrain.cpp)

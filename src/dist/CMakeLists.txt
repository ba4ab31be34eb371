# The environment convention is torch-free (the CLI and `pace launch` read it); the process
# group and its collectives run on LibTorch's c10d.
target_sources(pace_base PRIVATE
  environment.cpp)
target_sources(pace_learning PRIVATE
  process_group.cpp
  tensor_collectives.cpp)

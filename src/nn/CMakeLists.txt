target_sources(pace_base PRIVATE
  lr_schedule.cpp
  observation_layout.cpp)
target_sources(pace_learning PRIVATE
  checkpoint.cpp
  data_parallel_shards.cpp
  mlp.cpp
  observation_encoder.cpp
  torch_runtime.cpp
  visual_features.cpp
  weight_average.cpp)

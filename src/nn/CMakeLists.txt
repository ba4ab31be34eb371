target_sources(pace_learning PRIVATE
  torch_runtime.cpp)

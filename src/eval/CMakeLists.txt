# Torch-free: exact statistics.
target_sources(pace_base PRIVATE
  statistics.cpp)

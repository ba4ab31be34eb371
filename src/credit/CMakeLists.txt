target_sources(pace_base PRIVATE
  credit_labels.cpp)

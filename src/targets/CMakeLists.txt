target_sources(pace_base PRIVATE
  cost_normalizer.cpp
  phase_annotation.cpp
  phase_progress.cpp
  remaining_cost.cpp
  target_labels.cpp)

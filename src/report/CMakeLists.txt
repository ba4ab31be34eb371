# Torch-free: the run report of a `pace loop` run folder, above the loop whose
# folder layout and method registry it reads.
target_sources(pace_base PRIVATE
  report.cpp
  study_report.cpp)

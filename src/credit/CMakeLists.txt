target_sources(pace_base PRIVATE
  credit_export.cpp
  credit_labels.cpp
  credit_labelling.cpp
  cross_fitting.cpp
  outcome_credit.cpp
  phase_progress_credit.cpp)
# Labelling split over the ranks of a data-parallel group: the group runs on LibTorch's c10d.
target_sources(pace_learning PRIVATE
  sharded_labelling.cpp)

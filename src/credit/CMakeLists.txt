target_sources(pace_base PRIVATE
  credit_labels.cpp
  credit_labelling.cpp)

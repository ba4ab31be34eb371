target_sources(pace_base PRIVATE
  dataset_summary.cpp
  episode.cpp
  episode_store.cpp
  hdf5_guard.cpp
  hdf5_io.cpp
  hdf5_write_driver.cpp
  import.cpp
  labels_store.cpp
  validation.cpp)

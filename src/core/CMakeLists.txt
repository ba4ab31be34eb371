target_sources(pace_base PRIVATE
  atomic_file.cpp
  child_process.cpp
  config.cpp
  csv.cpp
  error.cpp
  kernel_choice.cpp
  log.cpp
  progress.cpp
  thread_pool.cpp)

target_sources(pace_cli PRIVATE
  data_commands.cpp
  main.cpp
  stats_commands.cpp)

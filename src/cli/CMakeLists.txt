target_sources(pace_cli PRIVATE
  credit_eval_command.cpp
  critic_commands.cpp
  critic_plot_command.cpp
  data_commands.cpp
  loop_commands.cpp
  main.cpp
  policy_commands.cpp
  policy_eval_command.cpp
  sim_commands.cpp
  stats_commands.cpp
  video_flags.cpp)

target_sources(pace_cli PRIVATE
  annotate_command.cpp
  annotate_server.cpp
  credit_eval_command.cpp
  credit_export_command.cpp
  critic_commands.cpp
  critic_plot_command.cpp
  data_commands.cpp
  dist_group.cpp
  encoder_flag.cpp
  guidance_flags.cpp
  features_commands.cpp
  launch_command.cpp
  loop_commands.cpp
  main.cpp
  policy_commands.cpp
  policy_eval_command.cpp
  sim_commands.cpp
  stats_commands.cpp
  study_command.cpp
  video_flags.cpp)

# The annotation page is a plain HTML file, embedded at configure time as a string constant
# (re-run automatically when the page changes), so the program serves it with no files beside it.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/annotate_page.html)
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/annotate_page.html PACE_ANNOTATE_PAGE)
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/annotate_page.h.in ${CMAKE_BINARY_DIR}/generated/cli/annotate_page.h @ONLY)
target_include_directories(pace_cli PRIVATE ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(pace_cli PRIVATE PkgConfig::HTTPLIB)

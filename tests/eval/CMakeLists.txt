pace_add_test(test_statistics test_statistics.cpp)
pace_add_test(test_stats_cli test_stats_cli.cpp)
# The CLI test runs the built program.
add_dependencies(test_stats_cli pace_cli)

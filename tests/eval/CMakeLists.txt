pace_add_test(test_statistics test_statistics.cpp)
pace_add_test(test_stats_cli test_stats_cli.cpp)
# The CLI test runs the built program.
add_dependencies(test_stats_cli pace_cli)
pace_add_test(test_rollout_evaluation test_rollout_evaluation.cpp)
target_include_directories(test_rollout_evaluation PRIVATE ${CMAKE_SOURCE_DIR}/tests)
pace_add_test(test_policy_eval_cli test_policy_eval_cli.cpp)
target_include_directories(test_policy_eval_cli PRIVATE ${CMAKE_SOURCE_DIR}/tests)
add_dependencies(test_policy_eval_cli pace_cli)

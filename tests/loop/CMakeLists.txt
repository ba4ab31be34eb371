pace_add_test(test_loop_config test_loop_config.cpp)
pace_add_test(test_loop_cli test_loop_cli.cpp)
target_include_directories(test_loop_cli PRIVATE ${CMAKE_SOURCE_DIR}/tests)

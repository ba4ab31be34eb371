pace_add_test(test_data_cli test_data_cli.cpp)
target_include_directories(test_data_cli PRIVATE ${CMAKE_SOURCE_DIR}/tests)

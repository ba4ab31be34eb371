pace_add_test(test_dist_environment test_dist_environment.cpp)
pace_add_test(test_packed_bytes test_packed_bytes.cpp)
pace_add_test(test_dist_training test_dist_training.cpp)
target_include_directories(test_dist_training PRIVATE ${CMAKE_SOURCE_DIR}/tests)
# Its ranks are processes of their own: one core each would be ideal, CTest must not add more.
set_tests_properties(test_dist_training PROPERTIES RUN_SERIAL TRUE)
pace_add_test(test_dist_loop test_dist_loop.cpp)
target_include_directories(test_dist_loop PRIVATE ${CMAKE_SOURCE_DIR}/tests)
set_tests_properties(test_dist_loop PROPERTIES RUN_SERIAL TRUE)

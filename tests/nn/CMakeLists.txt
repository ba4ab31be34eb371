pace_add_test(test_nn test_nn.cpp)
target_include_directories(test_nn PRIVATE ${CMAKE_SOURCE_DIR}/tests)
pace_add_test(test_visual_features test_visual_features.cpp)
target_include_directories(test_visual_features PRIVATE ${CMAKE_SOURCE_DIR}/tests)

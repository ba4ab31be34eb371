pace_add_test(test_loop_config test_loop_config.cpp)
pace_add_test(test_machine_record test_machine_record.cpp)
pace_add_test(test_loop_cli test_loop_cli.cpp)
target_include_directories(test_loop_cli PRIVATE ${CMAKE_SOURCE_DIR}/tests)
pace_add_test(test_loop_stages test_loop_stages.cpp)
target_include_directories(test_loop_stages PRIVATE ${CMAKE_SOURCE_DIR}/tests)
pace_add_test(test_study test_study.cpp)
target_include_directories(test_study PRIVATE ${CMAKE_SOURCE_DIR}/tests)
add_dependencies(test_study pace_cli)
# Five tiny studies (three of two seeds each): about 3 minutes on a quiet 2-core machine, 19
# on one shared five ways; more than the default limit allows on a busy one.
set_tests_properties(test_study PROPERTIES TIMEOUT 2400)

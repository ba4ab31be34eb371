pace_add_test(test_critic_metrics test_critic_metrics.cpp)
pace_add_test(test_critic_model test_critic_model.cpp)
pace_add_test(test_critic_learning test_critic_learning.cpp)
pace_add_test(test_critic_cli test_critic_cli.cpp)
foreach(t test_critic_metrics test_critic_model test_critic_learning test_critic_cli)
  target_include_directories(${t} PRIVATE ${CMAKE_SOURCE_DIR}/tests)
endforeach()
# The CLI test runs the `pace` binary.
add_dependencies(test_critic_cli pace_cli)

# One test program per unit, mirroring src/. pace_add_test(NAME SOURCE) registers it with CTest
# as one test per program (not one per case): fixtures that train a model in SetUpTestSuite
# then run once per program, and CTest's -j2 spreads the programs over the two cores.
# Every test program starts as `pace` does, on the portable kernels (core/kernel_choice.h), so
# that a test and the `pace` it runs round alike.
add_library(pace_test_main OBJECT support/test_main.cpp)
target_link_libraries(pace_test_main PRIVATE pace GTest::gtest)
function(pace_add_test name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE pace pace_test_main GTest::gtest)
  target_compile_options(${name} PRIVATE ${PACE_WARNINGS})
  target_compile_definitions(${name} PRIVATE PACE_BINARY="$<TARGET_FILE:pace_cli>"
                                             PACE_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  add_test(NAME ${name} COMMAND ${name} --gtest_brief=1)
  set_tests_properties(${name} PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=1" TIMEOUT 900)
endfunction()

foreach(layer core data targets sim nn critic credit policy eval loop dist cli)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/CMakeLists.txt)
    add_subdirectory(${layer})
  endif()
endforeach()

# Not a layer: README.md and docs/ checked against the repository they document.
add_subdirectory(docs)

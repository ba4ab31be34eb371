# One test program per unit, mirroring src/. pace_add_test(NAME SOURCE) registers it with CTest.
include(GoogleTest)
function(pace_add_test name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE pace GTest::gtest GTest::gtest_main)
  target_compile_options(${name} PRIVATE ${PACE_WARNINGS})
  target_compile_definitions(${name} PRIVATE PACE_BINARY="$<TARGET_FILE:pace_cli>"
                                             PACE_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=1")
endfunction()

foreach(layer core data targets sim nn critic credit policy eval loop dist cli)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/CMakeLists.txt)
    add_subdirectory(${layer})
  endif()
endforeach()

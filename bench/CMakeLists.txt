# Google Benchmark programs; run them by hand (see README "Benchmarks").
function(pace_add_bench name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE pace benchmark::benchmark)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR}/bench)
  target_compile_options(${name} PRIVATE ${PACE_WARNINGS})
endfunction()

file(GLOB bench_lists ${CMAKE_CURRENT_SOURCE_DIR}/*/CMakeLists.txt)
foreach(list ${bench_lists})
  get_filename_component(dir ${list} DIRECTORY)
  add_subdirectory(${dir})
endforeach()

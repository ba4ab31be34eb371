pace_add_bench(bench_policy bench_policy.cpp)
target_include_directories(bench_policy PRIVATE ${CMAKE_SOURCE_DIR}/tests)

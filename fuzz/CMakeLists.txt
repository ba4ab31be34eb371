# libFuzzer harnesses, a project of their own so that the main (g++) build is untouched:
#   cmake -S fuzz -B build-fuzz -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang
#   cmake --build build-fuzz -j2
# Each harness compiles only the sources it reads with (no LibTorch, no MuJoCo), instrumented
# for libFuzzer and AddressSanitizer. fuzz/run_campaign.sh builds, seeds and runs them.
cmake_minimum_required(VERSION 3.25)
project(pace_fuzz LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "the fuzz harnesses need clang (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
endif()

find_package(HDF5 REQUIRED COMPONENTS C CXX)
find_package(nlohmann_json REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TOMLPLUSPLUS REQUIRED IMPORTED_TARGET tomlplusplus)

set(SRC ${CMAKE_CURRENT_SOURCE_DIR}/../src)
set(SANITIZE -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined)

# The readers under test, instrumented.
add_library(pace_fuzz_readers STATIC
  ${SRC}/core/atomic_file.cpp
  ${SRC}/core/child_process.cpp
  ${SRC}/core/config.cpp
  ${SRC}/core/error.cpp
  ${SRC}/data/episode.cpp
  ${SRC}/data/episode_store.cpp
  ${SRC}/data/hdf5_guard.cpp
  ${SRC}/data/hdf5_io.cpp
  ${SRC}/data/hdf5_write_driver.cpp
  ${SRC}/data/labels_store.cpp
  ${SRC}/data/validation.cpp
  ${SRC}/critic/critic_config.cpp
  ${SRC}/nn/lr_schedule.cpp
  ${SRC}/policy/policy_config.cpp
  ${SRC}/credit/credit_labels.cpp
  ${SRC}/targets/remaining_cost.cpp)
target_include_directories(pace_fuzz_readers PUBLIC ${SRC})
target_include_directories(pace_fuzz_readers SYSTEM PUBLIC ${HDF5_INCLUDE_DIRS})
target_compile_options(pace_fuzz_readers PUBLIC ${SANITIZE})
target_link_options(pace_fuzz_readers PUBLIC -fsanitize=address,undefined)
target_link_libraries(pace_fuzz_readers PUBLIC ${HDF5_CXX_LIBRARIES} ${HDF5_LIBRARIES}
                      nlohmann_json::nlohmann_json PkgConfig::TOMLPLUSPLUS)

foreach(harness fuzz_store fuzz_labels fuzz_config)
  add_executable(${harness} ${harness}.cpp)
  target_link_libraries(${harness} PRIVATE pace_fuzz_readers)
  target_link_options(${harness} PRIVATE -fsanitize=fuzzer)
endforeach()

add_executable(make_seeds make_seeds.cpp)
target_link_libraries(make_seeds PRIVATE pace_fuzz_readers)

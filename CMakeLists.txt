cmake_minimum_required(VERSION 3.25)
# C is enabled because find_package(HDF5 COMPONENTS C CXX) needs it.
project(pace VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(PACE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(PACE_BUILD_BENCH "Build the Google Benchmark programs" ON)

find_package(Threads REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C CXX)
find_package(Torch REQUIRED)
# One thread pool for LibTorch and its BLAS (src/nn/torch_runtime.h): LibTorch loads OpenBLAS
# through the libblas.so.3 alternative, Debian's default being the pthread build with a pool
# of its own. The executables carry the OpenMP build's folder as DT_RPATH (not RUNPATH: only
# DT_RPATH is searched for libtorch_cpu's own dependencies), so they load the OpenMP OpenBLAS,
# which runs on LibTorch's OpenMP threads, whatever the system's alternative says.
find_path(PACE_OPENBLAS_OPENMP_DIR libopenblas.so.0 PATHS /usr/lib/${CMAKE_LIBRARY_ARCHITECTURE}/openblas-openmp
          NO_DEFAULT_PATH)
if(PACE_OPENBLAS_OPENMP_DIR)
  message(STATUS "BLAS: OpenMP OpenBLAS from ${PACE_OPENBLAS_OPENMP_DIR}")
else()
  message(WARNING "libopenblas0-openmp is not installed (scripts/install-deps installs it): the program "
                  "keeps OpenBLAS's pthread pool at one thread, so GEMMs run on one core")
endif()
# Debian's mujocoConfig.cmake names include paths of packages it does not depend on
# (libqhull_r), so the library and header are found directly.
find_library(MUJOCO_LIBRARY NAMES mujoco REQUIRED)
find_path(MUJOCO_INCLUDE_DIR mujoco/mujoco.h REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TOMLPLUSPLUS REQUIRED IMPORTED_TARGET tomlplusplus)
pkg_check_modules(OSMESA REQUIRED IMPORTED_TARGET osmesa)
# The annotation page's HTTP server (`pace data annotate --serve`), only in the program.
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
# Rollout videos (src/sim/video.h): H.264 in MP4 through Debian's ffmpeg libraries.
pkg_check_modules(LIBAV REQUIRED IMPORTED_TARGET libavformat libavcodec libswscale libavutil)

# Warnings for our own code only.
set(PACE_WARNINGS -Wall -Wextra)

# Two object libraries make up libpace: code without LibTorch (core, data, targets, sim,
# credit, statistics) compiles fast; learning code shares one precompiled <torch/torch.h>.
add_library(pace_base OBJECT)
add_library(pace_learning OBJECT)
foreach(part pace_base pace_learning)
  target_include_directories(${part} PUBLIC ${CMAKE_SOURCE_DIR}/src)
  target_compile_options(${part} PRIVATE ${PACE_WARNINGS})
  set_target_properties(${part} PROPERTIES POSITION_INDEPENDENT_CODE ON)
endforeach()
target_include_directories(pace_base SYSTEM PUBLIC ${HDF5_INCLUDE_DIRS} ${MUJOCO_INCLUDE_DIR})
target_link_libraries(pace_base PUBLIC
  ${HDF5_CXX_LIBRARIES} ${HDF5_LIBRARIES} ${MUJOCO_LIBRARY} PkgConfig::OSMESA PkgConfig::LIBAV
  spdlog::spdlog nlohmann_json::nlohmann_json PkgConfig::TOMLPLUSPLUS Threads::Threads)
# LibTorch parallelises with OpenMP; its header-inline at::parallel_for only runs in parallel
# when the caller is compiled with OpenMP too (critic labelling runs its passes through it).
# Only learning code is compiled with OpenMP (tests and benchmarks keep their flags); libgomp
# is linked to everything, as LibTorch itself needs it.
find_package(OpenMP REQUIRED COMPONENTS CXX)
target_link_libraries(pace_learning PUBLIC pace_base ${TORCH_LIBRARIES} ${OpenMP_CXX_LIBRARIES})
target_compile_options(pace_learning PRIVATE ${OpenMP_CXX_FLAGS})
target_include_directories(pace_learning SYSTEM PUBLIC ${TORCH_INCLUDE_DIRS})
target_precompile_headers(pace_learning PRIVATE src/nn/torch_pch.h)

add_subdirectory(src)

add_library(pace STATIC)
set_target_properties(pace PROPERTIES LINKER_LANGUAGE CXX)
target_link_libraries(pace PUBLIC pace_base pace_learning)
if(PACE_OPENBLAS_OPENMP_DIR)
  # Every executable linking libpace (the program, tests, benchmarks) gets the OpenMP BLAS.
  target_link_options(pace INTERFACE "LINKER:--disable-new-dtags" "LINKER:-rpath,${PACE_OPENBLAS_OPENMP_DIR}")
endif()

add_executable(pace_cli)
add_subdirectory(src/cli)
target_link_libraries(pace_cli PRIVATE pace CLI11::CLI11)
target_compile_options(pace_cli PRIVATE ${PACE_WARNINGS})
set_target_properties(pace_cli PROPERTIES OUTPUT_NAME pace RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

# Unity builds: the program's units compile in batches (CMake's UNITY_BUILD), so each batch reads
# the heavy headers (CLI11, nlohmann/json, spdlog, toml++, HDF5; LibTorch's inline code in
# pace_learning) and instantiates their templates once. What it saves on a cold build is in
# docs/performance.md. Off (-DPACE_UNITY_BUILD=OFF) for one unit per file, the faster
# incremental build when one file changes.
option(PACE_UNITY_BUILD "Compile libpace and the program in batches of units" ON)
if(PACE_UNITY_BUILD)
  set_target_properties(pace_base PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 16)
  set_target_properties(pace_learning PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 6)
  set_target_properties(pace_cli PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 10)
endif()

if(PACE_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()
if(PACE_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

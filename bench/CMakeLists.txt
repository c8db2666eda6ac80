# Optional benchmarks, built against the Firn tree one directory up.
#
# Standalone, from the repository root (what bench/migration_bench.md uses; nothing here touches
# the default Firn build):
#   cmake -S bench -B build-bench -DCMAKE_BUILD_TYPE=Release
#   cmake --build build-bench -j2
# Inside the Firn build (if the top level ever does add_subdirectory(bench)) the targets exist
# but stay out of `all`.
cmake_minimum_required(VERSION 3.25)
project(firn_bench LANGUAGES C CXX)

if(NOT TARGET firn_core)
  set(FIRN_BUILD_TESTS OFF)  # honoured by option() (CMP0077)
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  endif()
  add_subdirectory(${CMAKE_CURRENT_SOURCE_DIR}/.. firn EXCLUDE_FROM_ALL)
  set(_firn_bench_exclude "")
else()
  set(_firn_bench_exclude EXCLUDE_FROM_ALL)
endif()

if(NOT TARGET migration_bench)
  add_executable(migration_bench ${_firn_bench_exclude} ${CMAKE_CURRENT_SOURCE_DIR}/migration_bench.cpp)
  target_link_libraries(migration_bench PRIVATE firn_core)
  target_compile_options(migration_bench PRIVATE -Wall -Wextra)
endif()

# svd_bench: the small SVD / polar helpers and the snow model's per-particle calls against
# Eigen's JacobiSVD (Google Benchmark; skipped when it is not installed).
find_package(benchmark QUIET)
if(benchmark_FOUND AND NOT TARGET svd_bench)
  add_executable(svd_bench ${_firn_bench_exclude} ${CMAKE_CURRENT_SOURCE_DIR}/svd_bench.cpp)
  target_link_libraries(svd_bench PRIVATE firn_core benchmark::benchmark)
  target_compile_options(svd_bench PRIVATE -Wall -Wextra)
endif()

cmake_minimum_required(VERSION 3.25)
project(firn VERSION 0.1 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(FIRN_NATIVE "Optimise for the build machine's CPU (-march=native)" ON)
option(FIRN_BUILD_TESTS "Build the test suite" ON)
set(FIRN_SANITIZE "" CACHE STRING
    "Sanitizers for every target, a comma list for -fsanitize= (e.g. address,undefined); empty: none")
option(FIRN_FUZZ "Build the libFuzzer target firn_fuzz_scene (clang only)" OFF)

# Sanitizers apply to every target defined below (libraries, firn, tests, fuzzer), compile and
# link alike, so no object goes uninstrumented. The frame pointer gives usable stack traces;
# -fno-sanitize-recover=all makes an UndefinedBehaviorSanitizer finding abort the program (and so
# fail its test) instead of printing a line and carrying on.
if(FIRN_SANITIZE)
  add_compile_options(-fsanitize=${FIRN_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${FIRN_SANITIZE})
endif()
if(FIRN_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "FIRN_FUZZ needs clang's libFuzzer: configure with CC=clang CXX=clang++")
  endif()
  # Coverage instrumentation for everything (firn_scene above all), so libFuzzer sees which
  # branches of the parser an input reaches; libFuzzer's main is linked into the fuzzer only.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()

# --- dependencies: Debian packages or cluster modules (see README) -------------------
find_package(MPI REQUIRED COMPONENTS C CXX)
find_package(PkgConfig REQUIRED)
pkg_check_modules(PETSc REQUIRED IMPORTED_TARGET PETSc)
set(HDF5_PREFER_PARALLEL TRUE)
find_package(HDF5 REQUIRED COMPONENTS C)
if(NOT HDF5_IS_PARALLEL)
  message(FATAL_ERROR "Firn needs a parallel (MPI) HDF5; found a serial one at ${HDF5_INCLUDE_DIRS}. "
                      "On Debian: apt-get install libhdf5-openmpi-dev; on a cluster: load the parallel hdf5 module.")
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(tomlplusplus REQUIRED)

# --- the solver library ---------------------------------------------------------------
# Scene parsing (toml++ only) and output (MPI + HDF5 only) are libraries of their own, so they
# can be built and tested without the solver.
add_library(firn_scene
  src/scene.cpp
  src/scene_materials.cpp
  src/scene_bodies.cpp
  src/toml_reader.cpp
  src/toml_writer.cpp
  src/scene_input.cpp
  src/lattice.cpp
)
target_include_directories(firn_scene PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# The scene reader reads each material model's keys from its header (materials/registry.hpp): Eigen headers.
if(FIRN_FUZZ)
  # The fuzzer tests toml++'s parser as well: compiled here, header-only, with the coverage
  # instrumentation, the sanitizers and toml++'s own assertions (-UNDEBUG). The installed library
  # is built without them, so an input that breaks an assumption of its parser would go unseen.
  get_target_property(FIRN_TOML_INCLUDE tomlplusplus::tomlplusplus INTERFACE_INCLUDE_DIRECTORIES)
  target_include_directories(firn_scene SYSTEM PUBLIC ${FIRN_TOML_INCLUDE})
  target_compile_definitions(firn_scene PUBLIC TOML_HEADER_ONLY=1)
  target_compile_options(firn_scene PUBLIC -UNDEBUG)
  target_link_libraries(firn_scene PUBLIC Eigen3::Eigen)
else()
  target_link_libraries(firn_scene PUBLIC tomlplusplus::tomlplusplus Eigen3::Eigen)
endif()

add_library(firn_io src/io.cpp src/collective.cpp src/xdmf.cpp)
target_include_directories(firn_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(firn_io PUBLIC MPI::MPI_CXX hdf5::hdf5)

add_library(firn_core
  src/particles.cpp
  src/grid.cpp
  src/transfer.cpp
  src/transfer_parts.cpp
  src/implicit.cpp
  src/implicit_particles.cpp
  src/grid_update.cpp
  src/integrator.cpp
  src/boundary.cpp
  src/seeding.cpp
  src/layout.cpp
  src/diagnostics.cpp
  src/frames.cpp
  src/run_state.cpp
  src/signals.cpp
  src/simulation.cpp
  src/run.cpp
  src/grid_output.cpp
  src/checkpoint.cpp
  src/estimate.cpp
)
# The code version a checkpoint records: the project version and, in a git clone, the commit
# at configure time.
execute_process(COMMAND git describe --always --dirty WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
                OUTPUT_VARIABLE FIRN_GIT_DESCRIBE OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT FIRN_GIT_DESCRIBE)
  set(FIRN_GIT_DESCRIBE "no git")
endif()
set_source_files_properties(src/checkpoint.cpp PROPERTIES
  COMPILE_DEFINITIONS "FIRN_VERSION=\"${PROJECT_VERSION} (${FIRN_GIT_DESCRIBE})\"")
target_include_directories(firn_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(firn_core PUBLIC firn_scene firn_io MPI::MPI_CXX PkgConfig::PETSc hdf5::hdf5
                                       Eigen3::Eigen)
foreach(lib firn_scene firn_io firn_core)
  # -fno-math-errno: sqrt/floor inline as instructions (results unchanged; errno is never read).
  target_compile_options(${lib} PRIVATE -Wall -Wextra -fno-math-errno)
  if(FIRN_NATIVE)
    target_compile_options(${lib} PUBLIC -march=native)
  endif()
  # The batched kernels' 8-lane vectors (include/firn/svd_batch.hpp) never cross a call that is
  # not inlined, so the compilers' note that their calling convention differs without AVX-512
  # (FIRN_NATIVE=OFF) does not concern Firn.
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(${lib} PUBLIC -Wno-psabi)
  endif()
endforeach()

add_executable(firn src/main.cpp)
target_link_libraries(firn PRIVATE firn_core)

# --- tests ----------------------------------------------------------------------------
if(FIRN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# libFuzzer target for the scene parser and --set overrides (see tests/fuzz/CMakeLists.txt)
if(FIRN_FUZZ)
  add_subdirectory(tests/fuzz)
endif()

# Optional benchmark of particle migration, Firn's Migrator against PETSc's DMSwarm
# (bench/migration_bench.md): cmake --build build --target migration_bench
add_executable(migration_bench EXCLUDE_FROM_ALL bench/migration_bench.cpp)
target_link_libraries(migration_bench PRIVATE firn_core)
target_compile_options(migration_bench PRIVATE -Wall -Wextra)

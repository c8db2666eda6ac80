# Firn test suite. Units are GoogleTest executables; MPI tests run under mpirun.
find_package(GTest REQUIRED)
include(GoogleTest)

# How every MPI test starts its ranks, the one place that says so: Open MPI's mpirun
#   --allow-run-as-root  CI machines and containers run as root, which mpirun refuses otherwise
#                        (the flag changes nothing for other users);
#   --oversubscribe      tests ask for up to 4 ranks, more than a small machine has cores;
#   --bind-to none       CTest runs tests side by side, and ranks bound to cores would pile onto
#                        the same first cores.
# A CMake list: add_test uses it as is for the GoogleTest MPI executables, and every test of this
# directory gets it as the environment variable FIRN_MPIEXEC (joined with spaces; see the end of
# this file), from which the Python drivers build their commands (firn_run.py).
set(FIRN_MPIEXEC ${MPIEXEC_EXECUTABLE} --allow-run-as-root --oversubscribe --bind-to none)
set(FIRN_PYTHON /usr/bin/python3 CACHE FILEPATH "Python with h5py and numpy for output checks")

# CTest labels select tests by kind (ctest -L, e.g. the sanitizer run of .ci/run):
#   unit  serial GoogleTest units        npN  a test that runs N MPI ranks
#   cli   the firn command on one rank without mpirun

# firn_unit_test(NAME SOURCES...): serial GoogleTest executable, one CTest per TEST().
function(firn_unit_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE firn_core GTest::gtest GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)
endfunction()

# firn_mpi_test(NAME SOURCES... RANKS n1 n2 ...): a GoogleTest executable with an MPI/PETSc
# main (mpi_main.cpp), run once per rank count as NAME_npN.
function(firn_mpi_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;RANKS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/mpi_main.cpp)
  target_link_libraries(${name} PRIVATE firn_core GTest::gtest)
  foreach(np IN LISTS ARG_RANKS)
    add_test(NAME ${name}_np${np} COMMAND ${FIRN_MPIEXEC} -n ${np} $<TARGET_FILE:${name}>)
    set_tests_properties(${name}_np${np} PROPERTIES PROCESSORS ${np} TIMEOUT 600 LABELS np${np})
  endforeach()
endfunction()

include(${CMAKE_CURRENT_SOURCE_DIR}/unit_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/scene_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/io_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/mpi_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/physics_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/run_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/validation_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/grid_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/validation_flow_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/implicit_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/restart_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/hardening_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/hardening_scene_tests.cmake)

# FIRN_MPIEXEC for every test added above (the Python drivers read it; see the top of this file).
# APPEND keeps a test's own ENVIRONMENT entries.
string(JOIN " " FIRN_MPIEXEC_STRING ${FIRN_MPIEXEC})
get_property(firn_tests DIRECTORY PROPERTY TESTS)
set_property(TEST ${firn_tests} APPEND PROPERTY ENVIRONMENT "FIRN_MPIEXEC=${FIRN_MPIEXEC_STRING}")

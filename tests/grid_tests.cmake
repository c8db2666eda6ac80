# Grid output (output.grid, src/io.cpp write_grid, src/grid_output.cpp): grid_checks.py runs
# firn and validates grid_NNNNNN.h5 and grid.xmf against the particle frames; the compare
# tests check that 1, 2 and 3 ranks write the same grid; tamper checks that the checks fail
# on damaged output; paraview opens grid.xmf in ParaView's XDMF reader (skipped without it).
set(FIRN_GRID_CHECKS ${CMAKE_CURRENT_SOURCE_DIR}/grid_checks.py)
set(FIRN_GRID_DIR ${CMAKE_CURRENT_BINARY_DIR}/grid_output)

# firn_grid_run(NAME SCENE NP ARGS...): grid_NAME_npNP, output in FIRN_GRID_DIR/NAME_npNP/out.
function(firn_grid_run name scene np)
  add_test(NAME grid_${name}_np${np}
           COMMAND ${FIRN_PYTHON} ${FIRN_GRID_CHECKS} run $<TARGET_FILE:firn> ${scene}
                   ${FIRN_GRID_DIR}/${name}_np${np} --ranks ${np} ${ARGN})
  set_tests_properties(grid_${name}_np${np} PROPERTIES
    PROCESSORS ${np} TIMEOUT 600 FIXTURES_SETUP grid_${name}_np${np} LABELS np${np})
endfunction()

# firn_grid_compare(NAME NP): the np-rank grid files equal the 1-rank ones (1e-12 relative).
function(firn_grid_compare name np)
  add_test(NAME grid_${name}_compare_np1_np${np}
           COMMAND ${FIRN_PYTHON} ${FIRN_GRID_CHECKS} compare ${FIRN_GRID_DIR}/${name}_np1/out
                   ${FIRN_GRID_DIR}/${name}_np${np}/out --rtol 1e-12)
  set_tests_properties(grid_${name}_compare_np1_np${np} PROPERTIES
    TIMEOUT 120 FIXTURES_REQUIRED "grid_${name}_np1;grid_${name}_np${np}")
endfunction()

set(scenes ${CMAKE_CURRENT_SOURCE_DIR}/scenes)
# A 2-D box in free fall (node velocity = v0 + g t); np1 also checks that grid output leaves
# the particle frames unchanged and that output.enabled = false writes nothing.
firn_grid_run(freefall_2d ${scenes}/grid_freefall_2d.toml 1 --free-fall --extra)
firn_grid_run(freefall_2d ${scenes}/grid_freefall_2d.toml 2 --free-fall)
firn_grid_run(freefall_2d ${scenes}/grid_freefall_2d.toml 3 --free-fall)
firn_grid_compare(freefall_2d 2)
firn_grid_compare(freefall_2d 3)
# The small end-to-end scene (walls, a sticky floor, two materials colliding), shortened.
foreach(np 1 2 3)
  firn_grid_run(small_2d ${scenes}/small_2d.toml ${np} --set time.end=0.05)
endforeach()
firn_grid_compare(small_2d 2)
firn_grid_compare(small_2d 3)
# FLIP: 1 + 2 dim values per node, of which only mass and velocity are written.
firn_grid_run(small_2d_flip ${scenes}/small_2d.toml 2 --set time.end=0.05 --set physics.transfer="flip")
# A tiny 3-D box in free fall.
firn_grid_run(freefall_3d ${scenes}/grid_freefall_3d.toml 1 --free-fall)
firn_grid_run(freefall_3d ${scenes}/grid_freefall_3d.toml 2 --free-fall)
firn_grid_compare(freefall_3d 2)

add_test(NAME grid_checks_detect_damage
         COMMAND ${FIRN_PYTHON} ${FIRN_GRID_CHECKS} tamper ${FIRN_GRID_DIR}/small_2d_np2/out
                 ${FIRN_GRID_DIR}/tamper)
set_tests_properties(grid_checks_detect_damage PROPERTIES TIMEOUT 120 FIXTURES_REQUIRED grid_small_2d_np2)

add_test(NAME grid_paraview
         COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/paraview_grid_check.py
                 ${FIRN_GRID_DIR}/small_2d_np2/out ${FIRN_GRID_DIR}/freefall_3d_np2/out)
set_tests_properties(grid_paraview PROPERTIES
  TIMEOUT 300 SKIP_RETURN_CODE 77 FIXTURES_REQUIRED "grid_small_2d_np2;grid_freefall_3d_np2")

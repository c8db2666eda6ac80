# Output (src/io.cpp): io_test writes 2-D and 3-D particle frames and grid frames on 1, 3 and 4
# ranks and reads them back; check_output.py then validates the same particle files and the
# XDMF index independently (grid output end to end: grid_tests.cmake).
add_executable(io_test ${CMAKE_CURRENT_SOURCE_DIR}/io_test.cpp)
target_link_libraries(io_test PRIVATE firn_io GTest::gtest)

# N_total written by io_test on np ranks: rank 0 holds none when np > 1, rank r holds 3r+4
# (mirrors born_on() in io_test.cpp).
function(firn_io_expected_particles np out_var)
  set(total 0)
  math(EXPR last "${np} - 1")
  foreach(r RANGE ${last})
    if(NOT (np GREATER 1 AND r EQUAL 0))
      math(EXPR total "${total} + 3 * ${r} + 4")
    endif()
  endforeach()
  set(${out_var} ${total} PARENT_SCOPE)
endfunction()

foreach(np 1 3 4)
  set(outdir ${CMAKE_CURRENT_BINARY_DIR}/io_output_np${np})
  firn_io_expected_particles(${np} n_total)
  add_test(NAME io_test_np${np} COMMAND ${FIRN_MPIEXEC} -n ${np} $<TARGET_FILE:io_test> ${outdir})
  set_tests_properties(io_test_np${np} PROPERTIES
    PROCESSORS ${np} TIMEOUT 300 FIXTURES_SETUP io_output_np${np})
  add_test(NAME io_check_np${np}
    COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_output.py ${outdir}/2d ${outdir}/3d
            --expect-particles ${n_total} --expect-frames 2)
  set_tests_properties(io_check_np${np} PROPERTIES TIMEOUT 120 FIXTURES_REQUIRED io_output_np${np})
endforeach()

# ParaView for real (ctest -R paraview; also grid_paraview and restart_paraview): exit 77
# (skipped) without ParaView; bash setup.sh --test installs it, and .ci/run fails on a skipped
# test. io_paraview_np3 opens the np3 output in ParaView's XDMF reader.
firn_io_expected_particles(3 n_total)
add_test(NAME io_paraview_np3
  COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/paraview_check.py
          ${CMAKE_CURRENT_BINARY_DIR}/io_output_np3/2d ${CMAKE_CURRENT_BINARY_DIR}/io_output_np3/3d
          --expect-particles ${n_total} --expect-frames 2)
set_tests_properties(io_paraview_np3 PROPERTIES
  TIMEOUT 300 SKIP_RETURN_CODE 77 FIXTURES_REQUIRED io_output_np3)

# paraview_render runs a small 2-D scene, renders its last frame with
# postprocess/render_paraview.py under xvfb-run and checks that the PNG shows the particles where
# they are, and that the check rejects a render without them (--opacity 0).
add_test(NAME paraview_render
         COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/paraview_render.py $<TARGET_FILE:firn>
                 ${CMAKE_CURRENT_SOURCE_DIR}/scenes/small_2d.toml ${CMAKE_CURRENT_BINARY_DIR}/paraview_render
                 --ranks 1)
set_tests_properties(paraview_render PROPERTIES TIMEOUT 600 SKIP_RETURN_CODE 77 LABELS np1)

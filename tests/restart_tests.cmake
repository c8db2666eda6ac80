# Checkpoint and restart end to end (tests/restart_cli.py), CHECK:RANKS. Times measured on the
# 2-core machine shared with other jobs:
#   bit_identical  stopped (by a signal at an exact step) and restarted, once and twice, for an
#                  elastic, a plastic and an implicit scene: the same frames, particles.xmf,
#                  diagnostics.csv and last checkpoint as a run that never stopped, bit for bit
#                  (25-40 s)
#   kill           SIGKILL at each point of a checkpoint write, then --restart latest; and
#                  output.checkpoints_kept (15-25 s)
#   bad_input      missing, truncated, corrupt, incomplete, other scene, other dimension, newer
#                  format, no checkpoint for latest, bad --max-wall: exit 1, nothing written (8-15 s)
#   signals        SIGTERM to one rank, --max-wall, a second signal (20-30 s)
# A checkpoint written on one rank count and read on another: tests/checkpoint_test.cpp.
foreach(check_np bit_identical:2 kill:2 bad_input:1 bad_input:2 signals:2)
  string(REPLACE ":" ";" parts ${check_np})
  list(GET parts 0 check)
  list(GET parts 1 np)
  add_test(NAME restart_${check}_np${np}
           COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/restart_cli.py ${check} $<TARGET_FILE:firn>
                   ${CMAKE_CURRENT_BINARY_DIR}/restart_${check}_np${np} --ranks ${np})
  set_tests_properties(restart_${check}_np${np} PROPERTIES PROCESSORS ${np} TIMEOUT 900 LABELS np${np})
endforeach()
set_tests_properties(restart_bit_identical_np2 PROPERTIES FIXTURES_SETUP restart_output)
# ParaView opens a twice-restarted run's particles.xmf: 14 frames on one time axis, every value as
# in the HDF5 (tests/paraview_check.py; 716 particles in tests/scenes/small_2d.toml).
add_test(NAME restart_paraview
  COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/paraview_check.py
          ${CMAKE_CURRENT_BINARY_DIR}/restart_bit_identical_np2/elastic/on_frame_twice
          --expect-particles 716 --expect-frames 14)
set_tests_properties(restart_paraview PROPERTIES
  TIMEOUT 300 SKIP_RETURN_CODE 77 FIXTURES_REQUIRED restart_output)


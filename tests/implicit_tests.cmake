# The implicit integrator end to end (tests/implicit_cli.py): the step retries and the stop after
# them, and PETSc options under the prefix -implicit_, on 1 and 2 ranks. Each takes 2-4 s on a
# 2-core machine shared with other jobs.
foreach(check retry_stop retry_succeed petsc_options)
  foreach(np 1 2)
    add_test(NAME implicit_${check}_np${np}
             COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/implicit_cli.py ${check} $<TARGET_FILE:firn>
                     ${CMAKE_CURRENT_BINARY_DIR}/implicit_${check}_np${np} --ranks ${np})
    set_tests_properties(implicit_${check}_np${np} PROPERTIES PROCESSORS ${np} TIMEOUT 300 LABELS np${np})
  endforeach()
endforeach()

# Snow at 10x (and 1x) the explicit run's dt against the explicit run: inputs/snowball.toml at
# 1 cm cells; particles, ids, mass and the distribution of Jp (bands and measured values in
# implicit_cli.py). 15-40 s on the shared 2-core machine (the 1x implicit run is most of it).
add_test(NAME implicit_snowball_np2
         COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/implicit_cli.py snowball $<TARGET_FILE:firn>
                 ${CMAKE_CURRENT_BINARY_DIR}/implicit_snowball_np2 --ranks 2)
set_tests_properties(implicit_snowball_np2 PROPERTIES PROCESSORS 2 TIMEOUT 600 LABELS np2)

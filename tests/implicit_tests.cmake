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

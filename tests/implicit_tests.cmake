# The implicit integrator end to end (tests/implicit_cli.py), CHECK:RANKS. Times measured on the
# 2-core machine shared with other jobs:
#   retry_stop, retry_succeed  a step that fails after its retries stops the run; retries that
#                              succeed show in diagnostics.csv (2-4 s)
#   petsc_options              options under the prefix -implicit_ (3-4 s)
#   snowball                   snow at 10x (and 1x) the explicit run's dt against the explicit
#                              run, inputs/snowball.toml at 1 cm cells: particles, ids, mass and
#                              the distribution of Jp (13-42 s)
#   column_collapse            sand at 10x the explicit run's dt against the explicit run, the
#                              a = 0.5 case of column_collapse.py at its CI size: particles, ids,
#                              mass, runout and final height (28-57 s)
# The bands, and the values measured, are in implicit_cli.py.
foreach(check_np retry_stop:1 retry_stop:2 retry_succeed:1 retry_succeed:2 petsc_options:1 petsc_options:2
        snowball:2 column_collapse:2)
  string(REPLACE ":" ";" parts ${check_np})
  list(GET parts 0 check)
  list(GET parts 1 np)
  add_test(NAME implicit_${check}_np${np}
           COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/implicit_cli.py ${check} $<TARGET_FILE:firn>
                   ${CMAKE_CURRENT_BINARY_DIR}/implicit_${check}_np${np} --ranks ${np})
  set_tests_properties(implicit_${check}_np${np} PROPERTIES PROCESSORS ${np} TIMEOUT 600 LABELS np${np})
endforeach()

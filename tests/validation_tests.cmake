# Validation against published experiments (README "Validation"): 2-D, CI-sized, 2 ranks.
# Granular column collapse, Lube et al. 2005 (tests/column_collapse.py): one low column
# (a = 0.5, the linear regime) and one tall column (a = 6, the a^(2/3) regime), each run on
# 2 ranks and checked for runout and final height. 10-12 s each here on a quiet machine
# (60-80 s while the 2 cores also ran a bench and other builds).
foreach(a 0.5 6)
  add_test(NAME validation_column_collapse_a${a}_np2
           COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/column_collapse.py $<TARGET_FILE:firn>
                   ${CMAKE_CURRENT_BINARY_DIR}/validation_column_collapse_a${a} --ranks 2 --case ${a})
  set_tests_properties(validation_column_collapse_a${a}_np2 PROPERTIES PROCESSORS 2 TIMEOUT 600 LABELS np2)
endforeach()

# Validation against published experiments (README "Validation"): 2-D, CI-sized, 2 ranks.
# Granular column collapse, Lube et al. 2005 (tests/column_collapse.py): one low column
# (a = 0.5, the linear regime) and one tall column (a = 6, the a^(2/3) regime), each run on
# 2 ranks with 16 particles per cell and checked for runout and final height; the tall one
# again with the mu(I) rheology against the issue's height target (within -20 %, checked at
# +-20 %). About 10 s each here on a quiet machine.
foreach(a 0.5 6)
  add_test(NAME validation_column_collapse_a${a}_np2
           COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/column_collapse.py $<TARGET_FILE:firn>
                   ${CMAKE_CURRENT_BINARY_DIR}/validation_column_collapse_a${a} --ranks 2 --case ${a})
  set_tests_properties(validation_column_collapse_a${a}_np2 PROPERTIES PROCESSORS 2 TIMEOUT 600 LABELS np2)
endforeach()
add_test(NAME validation_column_collapse_a6_mu_i_np2
         COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/column_collapse.py $<TARGET_FILE:firn>
                 ${CMAKE_CURRENT_BINARY_DIR}/validation_column_collapse_a6_mu_i --ranks 2 --case 6
                 --set materials.sand.mu_s=0.5 --set materials.sand.mu_2=0.76 --height-tol 0.20)
set_tests_properties(validation_column_collapse_a6_mu_i_np2 PROPERTIES PROCESSORS 2 TIMEOUT 600 LABELS np2)

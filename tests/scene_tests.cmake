# Scene parsing tests: need only firn_scene (toml++), not the solver.
add_executable(scene_test ${CMAKE_CURRENT_SOURCE_DIR}/scene_test.cpp)
target_link_libraries(scene_test PRIVATE firn_scene GTest::gtest GTest::gtest_main)
# The bad-input scene files, so the test can check each one is rejected; the repository, for
# its scenes (inputs/, tests/scenes/).
target_compile_definitions(scene_test PRIVATE
  FIRN_BAD_INPUTS_DIR="${CMAKE_CURRENT_SOURCE_DIR}/bad_inputs" FIRN_REPO_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(scene_test PROPERTIES LABELS unit)

# Every bad input through the real command line: non-zero exit, a message naming the problem,
# nothing written.
add_test(NAME bad_input_cli COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/bad_input_cli.py
                                    $<TARGET_FILE:firn> ${CMAKE_CURRENT_SOURCE_DIR}/bad_inputs)
set_tests_properties(bad_input_cli PROPERTIES LABELS cli)

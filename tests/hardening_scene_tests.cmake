# The scene's way in and out (tests/hardening_scene_cli.py), CHECK:RANKS. Times measured on the
# 2-core machine shared with other jobs:
#   repeat          materials out of alphabetical order, with --set overrides; the scene.toml
#                   written, run again: every frame bit-identical, `material` included (3-5 s)
#   output_literal  --output with a backslash, a quote, spaces, a tab, a line break, ö, 雪: the
#                   output in exactly that directory; --output "" refused (10-20 s)
#   bad_input       the parser's input limits (inputs that crashed toml++ 3.3.0, invalid UTF-8,
#                   a directory or a FIFO as the scene, ...): exit 1, one message, nothing
#                   written (10-25 s)
#   stale_tmp       a killed run's .tmp files are removed by the next run (1-3 s)
# The limits and the serializer are unit-tested in scene_test (tests/scene_test.cpp);
# the limits on 1 rank in bad_input_cli.
foreach(check_np repeat:2 output_literal:2 bad_input:2 stale_tmp:2)
  string(REPLACE ":" ";" parts ${check_np})
  list(GET parts 0 check)
  list(GET parts 1 np)
  add_test(NAME hardening_scene_${check}_np${np}
           COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/hardening_scene_cli.py ${check} $<TARGET_FILE:firn>
                   ${CMAKE_CURRENT_BINARY_DIR}/hardening_scene_${check}_np${np} --ranks ${np})
  set_tests_properties(hardening_scene_${check}_np${np} PROPERTIES PROCESSORS ${np} TIMEOUT 600 LABELS np${np})
endforeach()

# Hardening (tests/hardening_cli.py), CHECK:RANKS. Times measured on the 2-core machine:
#   write_failure  a write failing on one rank only (FIRN_TEST_WRITE_FAIL), in a particle frame, a
#                  grid frame and a checkpoint: exit 3 within seconds, one message, earlier frames
#                  readable (5-8 s)
#   full_disk      a real full file system (a 1 MiB tmpfs, mounted as root): exit 3, "No space
#                  left on device", earlier frames readable (2-4 s)
#   limits         refused before allocating, exit 1, nothing written: 16 TiB of particles, over
#                  domain.max_memory, PETSc's index range, an int overflow of an axis, 1e8 frames,
#                  time.end = 1e300, more output than the file system's free space (15-20 s)
#   setup_signal   SIGTERM and SIGINT while 1.2 million particles are seeded: the rank ends at
#                  once, exit 4, nothing written (8-12 s)
#   schedule       output.interval = 1e-300 and time.end = 1e300 (--ignore-limits): the run steps
#                  and answers SIGTERM (8-10 s)
#   out_of_memory  4e9 particles past the limits: std::bad_alloc becomes one message, exit 3
#                  (30-45 s: counting the lattice); np1 only, not under the sanitizers (whose
#                  allocator refuses such a request by aborting)
foreach(check_np write_failure:2 write_failure:3 full_disk:2 full_disk:3 limits:2 setup_signal:1 setup_signal:2
        schedule:2 out_of_memory:1)
  string(REPLACE ":" ";" parts ${check_np})
  list(GET parts 0 check)
  list(GET parts 1 np)
  add_test(NAME hardening_${check}_np${np}
           COMMAND ${FIRN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/hardening_cli.py ${check} $<TARGET_FILE:firn>
                   ${CMAKE_CURRENT_BINARY_DIR}/hardening_${check}_np${np} --ranks ${np})
  set_tests_properties(hardening_${check}_np${np} PROPERTIES PROCESSORS ${np} TIMEOUT 600 LABELS np${np})
endforeach()

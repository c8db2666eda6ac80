# Physics against exact or published results: free fall, Sulsky's colliding disks, hydrostatic
# column, vibrating bar. 2-D and small; on 1 and 2 ranks.
firn_mpi_test(physics_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/physics_test.cpp RANKS 1 2)

# Distributed core: P2G conservation, migration, 1-rank vs N-rank equality.
firn_mpi_test(mpi_core_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/mpi_core_test.cpp RANKS 1 2 3 4)
# The implicit update: Taylor tests of its energy, gradient and Hessian, energy decay, walls, and
# 1 rank against 2, 3 and 4 ranks.
# Checkpoints: every particle field stored and read back exactly, a restart on another rank count
# (2 -> 1 on 2 ranks; 2 -> 1, 3, 4, 4 -> 1 and 3 -> 4 on 4), a corrupt dataset refused.
firn_mpi_test(checkpoint_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/checkpoint_test.cpp RANKS 2 4)
firn_mpi_test(implicit_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/implicit_test.cpp RANKS 1 2 3 4)
# Communication counters (comm_counters.hpp): the halo counts against the DMDA's split, the
# migration counts against the particles that changed rank, zero on 1 rank.
firn_mpi_test(comm_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/comm_test.cpp RANKS 1 2 3 4)

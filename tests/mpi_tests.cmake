# Distributed core: P2G conservation, migration, 1-rank vs N-rank equality.
firn_mpi_test(mpi_core_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/mpi_core_test.cpp RANKS 1 2 3 4)
# The implicit update: Taylor tests of its energy, gradient and Hessian, energy decay, walls, and
# 1 rank against 2, 3 and 4 ranks.
firn_mpi_test(implicit_test SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/implicit_test.cpp RANKS 1 2 3 4)

// Checked PETSc calls: FIRN_PETSC(PetscCall(...)) throws firn::RunError naming the call, the
// source line and the rank. For code linked against PETSc; MPI-only code uses firn/check.hpp.
#pragma once

#include <petscsys.h>

#include <string>

#include "firn/check.hpp"

namespace firn {

[[noreturn]] inline void petsc_failure(PetscErrorCode code, const char* call, const char* file, int line) {
  const char* text = nullptr;
  PetscErrorMessage(code, &text, nullptr);
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  throw RunError("rank " + std::to_string(rank) + ": PETSc error " + std::to_string(int(code)) + " (" +
                 (text ? text : "?") + ") in " + call + " at " + file + ":" + std::to_string(line));
}

}  // namespace firn

#define FIRN_PETSC(...)                                                                    \
  do {                                                                                     \
    const PetscErrorCode firn_ierr_ = (__VA_ARGS__);                                       \
    if (PetscUnlikely(firn_ierr_)) ::firn::petsc_failure(firn_ierr_, #__VA_ARGS__, __FILE__, __LINE__); \
  } while (0)

// Checked PETSc and MPI calls: a failure becomes a C++ exception that names the call, the
// source line and the rank, so it surfaces in main() and the run stops with a clear message.
#pragma once

#include <mpi.h>
#include <petscsys.h>

#include <stdexcept>
#include <string>

namespace firn {

/// A run failure (not bad input): an unstable step, a lost particle, a library error.
struct RunError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
/// A failure every rank detected together (a blown-up step): all ranks throw it, rank 0 reports.
struct StepFailure : RunError {
  using RunError::RunError;
};
/// The run was asked to stop by a signal; every rank throws it after the frame is written.
struct Interrupted : RunError {
  using RunError::RunError;
};

[[noreturn]] inline void petsc_failure(PetscErrorCode code, const char* call, const char* file, int line) {
  const char* text = nullptr;
  PetscErrorMessage(code, &text, nullptr);
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  throw RunError("rank " + std::to_string(rank) + ": PETSc error " + std::to_string(int(code)) + " (" +
                 (text ? text : "?") + ") in " + call + " at " + file + ":" + std::to_string(line));
}

[[noreturn]] inline void mpi_failure(int code, const char* call, const char* file, int line) {
  char text[MPI_MAX_ERROR_STRING];
  int len = 0;
  MPI_Error_string(code, text, &len);
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  throw RunError("rank " + std::to_string(rank) + ": MPI error (" + std::string(text, len) + ") in " + call +
                 " at " + file + ":" + std::to_string(line));
}

}  // namespace firn

#define FIRN_PETSC(...)                                                                    \
  do {                                                                                     \
    const PetscErrorCode firn_ierr_ = (__VA_ARGS__);                                       \
    if (PetscUnlikely(firn_ierr_)) ::firn::petsc_failure(firn_ierr_, #__VA_ARGS__, __FILE__, __LINE__); \
  } while (0)

#define FIRN_MPI(...)                                                                     \
  do {                                                                                    \
    const int firn_mpi_err_ = (__VA_ARGS__);                                              \
    if (firn_mpi_err_ != MPI_SUCCESS) ::firn::mpi_failure(firn_mpi_err_, #__VA_ARGS__, __FILE__, __LINE__); \
  } while (0)

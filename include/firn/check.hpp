// Checked MPI calls and Firn's run-failure types. A failed call becomes a C++ exception that
// names the call, so it surfaces in main() and the run stops with a clear message.
//
// This header needs MPI only, so the output library (MPI + HDF5) uses it too. The PETSc
// counterpart, FIRN_PETSC, is in firn/check_petsc.hpp; code built against PETSc gets it from
// this header as well, so that one include serves the solver.
#pragma once

#include <mpi.h>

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

/// An output step failed (a write, a rename, a full disk on one rank): the ranks agreed on it,
/// so every rank throws it with the same message; rank 0 reports it (exit status 3).
struct OutputFailure : RunError {
  using RunError::RunError;
};

/// Throws the RunError for MPI error `code` returned by `call` (the call's source text).
/// Without a context the message names the rank and the source line, for failures deep in
/// the solver; with one (e.g. the file being written) it reads "context: MPI_Name failed:
/// text", the form the output library's messages have.
[[noreturn]] inline void mpi_failure(int code, const char* call, const char* file, int line,
                                     const std::string& context = {}) {
  char text[MPI_MAX_ERROR_STRING];
  int len = 0;
  if (MPI_Error_string(code, text, &len) != MPI_SUCCESS) len = 0;
  const std::string what(text, len);
  if (!context.empty()) {
    const std::string source(call);
    throw RunError(context + ": " + source.substr(0, source.find('(')) + " failed: " + what);
  }
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  throw RunError("rank " + std::to_string(rank) + ": MPI error (" + what + ") in " + call + " at " +
                 file + ":" + std::to_string(line));
}

}  // namespace firn

/// FIRN_MPI(MPI_Call(...)): throws firn::RunError unless the call returns MPI_SUCCESS.
#define FIRN_MPI(...)                                                                     \
  do {                                                                                    \
    const int firn_mpi_err_ = (__VA_ARGS__);                                              \
    if (firn_mpi_err_ != MPI_SUCCESS) ::firn::mpi_failure(firn_mpi_err_, #__VA_ARGS__, __FILE__, __LINE__); \
  } while (0)

/// FIRN_MPI_IN(context, MPI_Call(...)): the same, the message starting with `context` (a
/// std::string, e.g. the file an output step writes).
#define FIRN_MPI_IN(context, ...)                                                         \
  do {                                                                                    \
    const int firn_mpi_err_ = (__VA_ARGS__);                                              \
    if (firn_mpi_err_ != MPI_SUCCESS)                                                     \
      ::firn::mpi_failure(firn_mpi_err_, #__VA_ARGS__, __FILE__, __LINE__, (context));   \
  } while (0)

#if __has_include(<petscsys.h>)
#include "firn/check_petsc.hpp"
#endif

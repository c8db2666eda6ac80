// Agreement across ranks: a failure that only some ranks see (rank 0 reading a file, one
// rank's argument check) becomes the same exception on every rank, instead of the others
// waiting forever in the next collective call. MPI only; every MPI call is checked.
#pragma once

#include <mpi.h>

#include <exception>
#include <stdexcept>
#include <string>
#include <utility>

namespace firn {

/// This rank's number in `comm`; `context` names the caller in an MPI failure's message.
int comm_rank(MPI_Comm comm, const std::string& context);

/// Collective: `text` as rank `root` has it, on every rank (its length goes first, so the
/// other ranks need not know it).
std::string broadcast_string(MPI_Comm comm, std::string text, int root, const std::string& context);

/// Collective: "" on every rank if every rank's `local_error` is empty; else, on every rank,
/// the message of the lowest rank with one, followed by " (on rank N)" unless N is 0.
std::string agreed_error(MPI_Comm comm, const std::string& local_error, const std::string& context);

/// Collective: if any rank has a non-empty `local_error`, every rank throws
/// Error(agreed_error(...)).
template <class Error = std::runtime_error>
void agree_or_throw(MPI_Comm comm, const std::string& local_error, const std::string& context) {
  std::string message = agreed_error(comm, local_error, context);
  if (!message.empty()) throw Error(message);
}

/// Runs `body`; returns the message of the std::exception it threw, or "" if it returned.
template <class F>
std::string capture_error(F&& body) {
  try {
    std::forward<F>(body)();
  } catch (const std::exception& e) {
    return e.what();
  }
  return {};
}

/// Collective: rank 0 runs `body` (e.g. a file-system step done once); if it throws, every
/// rank throws Error with its message.
template <class Error = std::runtime_error, class F>
void run_on_root(MPI_Comm comm, const std::string& context, F&& body) {
  std::string error;
  if (comm_rank(comm, context) == 0) error = capture_error(std::forward<F>(body));
  agree_or_throw<Error>(comm, error, context);
}

}  // namespace firn

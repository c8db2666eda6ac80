#include "firn/collective.hpp"

#include <climits>

#include "firn/check.hpp"

namespace firn {

int comm_rank(MPI_Comm comm, const std::string& context) {
  int rank = 0;
  FIRN_MPI_IN(context, MPI_Comm_rank(comm, &rank));
  return rank;
}

std::string broadcast_string(MPI_Comm comm, std::string text, int root, const std::string& context) {
  unsigned long long len = text.size();
  FIRN_MPI_IN(context, MPI_Bcast(&len, 1, MPI_UNSIGNED_LONG_LONG, root, comm));
  if (len > static_cast<unsigned long long>(INT_MAX)) {
    // Every rank has the same len here, so every rank throws.
    throw RunError(context + ": " + std::to_string(len) + " bytes are too many for one MPI_Bcast");
  }
  text.resize(len);
  if (len > 0) FIRN_MPI_IN(context, MPI_Bcast(text.data(), static_cast<int>(len), MPI_CHAR, root, comm));
  return text;
}

std::string agreed_error(MPI_Comm comm, const std::string& local_error, const std::string& context) {
  const int rank = comm_rank(comm, context);
  int mine = local_error.empty() ? INT_MAX : rank;
  int first = INT_MAX;
  FIRN_MPI_IN(context, MPI_Allreduce(&mine, &first, 1, MPI_INT, MPI_MIN, comm));
  if (first == INT_MAX) return {};
  std::string message = broadcast_string(comm, local_error, first, context);
  if (first != 0) message += " (on rank " + std::to_string(first) + ")";
  return message;
}

}  // namespace firn

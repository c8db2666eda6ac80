// Communication counters: what one rank sent in the exchanges of the distributed step (the two
// halo exchanges, particle migration, the move after a new split), counted as each happens. The
// summary line reports them summed and maximised over the ranks (run.cpp; README, "Console
// output"), and bench/comm_model.py fits the communication model of bench/README.md to them.
// Plain counters: no MPI here, and counting never adds a message.
#pragma once

#include <cstdint>

namespace firn {

/// Bytes and point-to-point messages one rank sent (to other ranks; a copy to itself is not
/// communication and is never counted).
struct Traffic {
  std::uint64_t bytes = 0, messages = 0;
  Traffic& operator+=(const Traffic& t) {
    bytes += t.bytes;
    messages += t.messages;
    return *this;
  }
};

/// What one Migrator sent: the packed particles (`particles`: one message to each neighbour that
/// got any, Particles::packed_doubles() doubles per particle), the count exchange before them
/// (`counts`: one int to every neighbour, also when it gets none), and how many particles left.
struct MigrationTraffic {
  Traffic particles, counts;
  std::uint64_t moved = 0;
};

/// This rank's sends since the Simulation was built (a restarted run counts from the restart).
struct CommCounters {
  Traffic halo_p2g;            // Grid::scatter_add: ghost contributions to their owners
  Traffic halo_g2p;            // Grid::gather: owned values to the ranks that ghost them
  MigrationTraffic migrate;    // the steps' Migrator::migrate
  MigrationTraffic rebalance;  // move_to_owners after a new split (domain.rebalance_interval)
};

}  // namespace firn

// Timing: Firn's phases as PETSc log events, so -log_view shows where the time goes. Every
// event is registered under the PETSc class "Firn". The events:
//   FirnSort        particle sort by (material, owner node)       layout.cpp
//   FirnP2G         particle-to-grid transfer                      integrator.cpp
//   FirnScatterAdd  sum of the ghost nodes' P2G into their owners  integrator.cpp
//   FirnGridUpdate  explicit grid momentum update                  integrator.cpp
//   FirnBoundaries  boundary conditions and colliders              integrator.cpp
//   FirnGather      halo fill of the updated grid                  simulation.cpp
//   FirnG2P         grid-to-particle transfer, particle update     simulation.cpp
//   FirnMigrate     particles moved to their new owner ranks       simulation.cpp
//   FirnOutput      one frame: particles, and the grid if enabled  frames.cpp
//   FirnRebalance   recut of the domain split (rebalance_interval) simulation.cpp
//   FirnGridOutput  grid output: frame 0's projection, each grid   grid_output.cpp
//                   file (inside FirnOutput)
//
// Use: keep the event in a function-local static (registered once, after PetscInitialize),
// and time a block with a LogScope:
//   static const PetscLogEvent event = firn::register_log_event("FirnSort");
//   firn::LogScope scope(event);
#pragma once

#include <petsclog.h>

#include <map>
#include <string>

#include "firn/check_petsc.hpp"

namespace firn {

/// The PETSc class "Firn" that Firn's events belong to, registered on the first call.
inline PetscClassId log_class() {
  static const PetscClassId id = [] {
    PetscClassId c;
    FIRN_PETSC(PetscClassIdRegister("Firn", &c));
    return c;
  }();
  return id;
}

/// The event `name` under the class "Firn", registered at the first call for that name (two
/// stages that time the same phase, e.g. the explicit and the implicit P2G, share its event).
inline PetscLogEvent register_log_event(const char* name) {
  static std::map<std::string, PetscLogEvent> events;
  const auto found = events.find(name);
  if (found != events.end()) return found->second;
  PetscLogEvent event;
  FIRN_PETSC(PetscLogEventRegister(name, log_class(), &event));
  events.emplace(name, event);
  return event;
}

/// Times its scope as `event` (PetscLogEventBegin here, PetscLogEventEnd when it ends).
class LogScope {
 public:
  explicit LogScope(PetscLogEvent event) : event_(event) { FIRN_PETSC(PetscLogEventBegin(event_, 0, 0, 0, 0)); }
  // The end is not checked: a destructor must not throw, and a failure here only loses a
  // timing sample.
  ~LogScope() { (void)PetscLogEventEnd(event_, 0, 0, 0, 0); }
  LogScope(const LogScope&) = delete;
  LogScope& operator=(const LogScope&) = delete;

 private:
  PetscLogEvent event_;
};

}  // namespace firn

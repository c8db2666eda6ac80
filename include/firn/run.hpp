// Running a parsed scene: what main() calls once the scene is read and checked.
#pragma once

#include <mpi.h>

#include <functional>
#include <string>

#include "firn/scene.hpp"

namespace firn {

struct RunOptions {
  bool check_only = false;            // validate, describe, exit
  std::string restart;                // --restart: "", "latest", "auto" or a checkpoint file
  bool ignore_limits = false;         // --ignore-limits: run despite the soft limits (estimate.hpp)
  std::function<void()> after_setup;  // called once everything is built, before any output
};

/// Collective: builds the simulation for the scene's dimension and runs it (or with
/// check_only prints the --check report). Returns the process exit status; failures throw
/// (SceneError, StepFailure, Interrupted, RunError: main() maps them to exit statuses).
int run_scene(MPI_Comm comm, const Scene& scene, const RunOptions& options);

/// What run_scene is doing ("setting up ...", "running"), for an out-of-memory message.
const char* run_phase();

}  // namespace firn

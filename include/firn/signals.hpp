// Stop requests: SIGTERM, SIGINT and SIGUSR1 (a batch system's warning before the wall-time
// limit) set a flag that the step's one reduction shares among the ranks; the run then finishes
// the step, writes a checkpoint and a last frame, and every rank throws Interrupted (exit
// status 4). A second signal ends the process at once (exit status 128 + the signal's number).
// During the set-up (from install_stop_handlers() until end_of_setup(), before anything is
// written) a signal ends the process at once with exit status 4: nothing to save yet.
// The wall-time budget (--max-wall, time.max_wall_seconds) is measured on the clock here.
#pragma once

namespace firn {

void install_stop_handlers();
/// The set-up is over (the output is about to be opened): signals now stop the run cleanly.
void end_of_setup();
/// True once a stop signal reached this process (async-signal-safe flag).
bool stop_signal();
/// Test hook: SIGTERM to this process during step `step` if FIRN_TEST_SIGNAL_AT_STEP is
/// "STEP" (rank 0) or "STEP:RANK" and names this step and rank (a signal at an exact step).
void signal_for_tests(long step, int rank);
/// Wall seconds since the process started (steady clock; the budget's clock).
double wall_seconds();

}  // namespace firn

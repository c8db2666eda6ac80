// Stop requests: SIGTERM, SIGINT and SIGUSR1 (a batch system's warning before the wall-time
// limit) set a flag that the step's one reduction shares among the ranks; the run then finishes
// the step, writes a frame and every rank throws Interrupted (exit status 4).
#pragma once

namespace firn {

void install_stop_handlers();
/// True once a stop signal reached this process (async-signal-safe flag).
bool stop_signal();

}  // namespace firn

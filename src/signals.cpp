#include "firn/signals.hpp"

#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <initializer_list>

namespace firn {

namespace {
volatile std::sig_atomic_t stop_signal_received = 0;
volatile std::sig_atomic_t in_setup = 1;
extern "C" void on_stop_signal(int signal) {
  // During the set-up nothing is written yet and no step would hear the request soon (seeding
  // a large scene takes minutes): leave at once, "stopped, nothing lost".
  if (in_setup) _exit(4);
  if (stop_signal_received) _exit(128 + signal);  // asked twice: no clean stop wanted
  stop_signal_received = 1;
}
// Static initialisation runs before main(): close enough to the process's start.
const auto process_start = std::chrono::steady_clock::now();
}  // namespace

void install_stop_handlers() {
  struct sigaction action = {};
  action.sa_handler = on_stop_signal;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESTART;  // interrupted system calls (file writes) resume
  for (int signal : {SIGTERM, SIGINT, SIGUSR1}) sigaction(signal, &action, nullptr);
}

bool stop_signal() { return stop_signal_received != 0; }

void end_of_setup() { in_setup = 0; }

void signal_for_tests(long step, int rank) {
  static const char* wanted = std::getenv("FIRN_TEST_SIGNAL_AT_STEP");  // "STEP" or "STEP:RANK"
  if (wanted == nullptr) return;
  char* end = nullptr;
  const long at = std::strtol(wanted, &end, 10);
  const long on = *end == ':' ? std::strtol(end + 1, nullptr, 10) : 0;
  if (at == step && on == rank) std::raise(SIGTERM);
}

double wall_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - process_start).count();
}

}  // namespace firn

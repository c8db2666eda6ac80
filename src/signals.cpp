#include "firn/signals.hpp"

#include <csignal>

namespace firn {

namespace {
volatile std::sig_atomic_t stop_signal_received = 0;
extern "C" void on_stop_signal(int) { stop_signal_received = 1; }
}  // namespace

void install_stop_handlers() {
  std::signal(SIGTERM, on_stop_signal);
  std::signal(SIGINT, on_stop_signal);
  std::signal(SIGUSR1, on_stop_signal);
}

bool stop_signal() { return stop_signal_received != 0; }

}  // namespace firn

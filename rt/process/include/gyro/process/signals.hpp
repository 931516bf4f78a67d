// SIGINT and SIGTERM as a stop request, for the processes' loops.
#pragma once

namespace gyro::process {

// Installs handlers for SIGINT and SIGTERM that only record the signal (async-signal
// safe); the loops poll stop_signal().  With SA_RESTART, as std::signal gives: a bounded
// receive is resumed (not reported as a transport error), while clock_nanosleep is never
// restarted (signal(7)) and returns EINTR, so a realtime loop looks at once.
void install_stop_signals();
// The signal that asked to stop (SIGINT or SIGTERM), 0 while none.  Real-time safe.
int stop_signal();
// For tests: forget a recorded signal.
void clear_stop_signal();

}  // namespace gyro::process

# rt/: the real-time side.  control holds the pure control laws (used offline too);
# runner the loop body and state machine; process what both real-time processes share
# (scheduling, deadline pacing, latency statistics, the transport factory); gyro-rt the
# process.
add_subdirectory(control)
add_subdirectory(runner)
add_subdirectory(process)
add_subdirectory(gyro-rt)

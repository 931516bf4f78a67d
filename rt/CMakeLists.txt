# rt/: the real-time side.  control holds the pure control laws (used offline too);
# runner the loop body and state machine; gyro-rt the process.
add_subdirectory(control)
add_subdirectory(runner)
add_subdirectory(gyro-rt)

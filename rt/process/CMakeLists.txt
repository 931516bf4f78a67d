# gyro_process: what gyro-rt and gyro-emulator share as real-time processes -- the
# scheduling (SCHED_FIFO, mlockall), absolute-deadline pacing on CLOCK_MONOTONIC, wake-up
# latency statistics, SIGINT/SIGTERM as a stop flag, the JSON-lines progress file, and
# the one place a transport is chosen from the [bus] table.
add_library(gyro_process
  src/latency_stats.cpp
  src/realtime.cpp
  src/signals.cpp
  src/progress.cpp
  src/transport.cpp)
target_include_directories(gyro_process PUBLIC include)
target_link_libraries(gyro_process PUBLIC gyro_bus)

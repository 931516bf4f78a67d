# gyro_runner: the HIL runner's loop body (cycle(): read -> update -> write) and state
# machine, over a bus::Transport.  No clocks, no threads but the identification worker.
#   runner          the state machine and cycle()
#   bus_side        frames in and out, counters, the lockstep retry
#   calibrate, trim, operate   one procedure per state
#   deflect_ramp (header), record_phase, procedure   what the procedures share
find_package(Threads REQUIRED)
add_library(gyro_runner
  src/runner_config.cpp
  src/runner.cpp
  src/bus_side.cpp
  src/report_frames.cpp
  src/procedure.cpp
  src/record_phase.cpp
  src/calibrate.cpp
  src/trim.cpp
  src/operate.cpp
  src/frontend_bus_side.cpp
  src/frontend_capture.cpp
  src/frontend_procedures.cpp
  src/frontend_runner.cpp)
# front-end mode: frontend_runner (the state machine), frontend_bus_side, frontend_capture
# (capture, record transfer, identification), frontend_procedures (CALIBRATE, TRIM, OPERATE)
target_include_directories(gyro_runner PUBLIC include)
target_link_libraries(gyro_runner PUBLIC gyro_control gyro_identification gyro_trim gyro_bus Threads::Threads
  PRIVATE tomlplusplus::tomlplusplus)

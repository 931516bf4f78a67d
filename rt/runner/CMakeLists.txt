# gyro_runner: the HIL runner's loop body (cycle(): read -> update -> write) and state
# machine, over a bus::Transport.  No clocks, no threads but the identification worker.
find_package(Threads REQUIRED)
add_library(gyro_runner src/runner_config.cpp src/runner.cpp)
target_include_directories(gyro_runner PUBLIC include)
target_link_libraries(gyro_runner PUBLIC gyro_control gyro_identification gyro_trim gyro_bus Threads::Threads)

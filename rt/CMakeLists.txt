# gyro_control: the runtime's control laws and state estimator (pure, real-time safe).
add_library(gyro_control src/control.cpp src/estimator.cpp)
target_include_directories(gyro_control PUBLIC include)
target_link_libraries(gyro_control PUBLIC gyro_model)

# gyro_runner: the HIL runner's loop body (cycle(): read -> update -> write) and state
# machine, over a bus::Transport.  No clocks, no threads but the identification worker.
find_package(Threads REQUIRED)
add_library(gyro_runner src/runner.cpp)
target_include_directories(gyro_runner PUBLIC include)
target_link_libraries(gyro_runner PUBLIC gyro_control gyro_calibration gyro_drivers Threads::Threads)

add_executable(gyro-rt gyro-rt/main.cpp)
target_link_libraries(gyro-rt PRIVATE gyro_runner CLI11::CLI11 nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus)

# gyro_control: the runtime's control laws (pure, real-time safe).  The gyro-rt process
# (HIL runner) lands on top of it with the runtime issue.
add_library(gyro_control src/control.cpp src/estimator.cpp)
target_include_directories(gyro_control PUBLIC include)
target_link_libraries(gyro_control PUBLIC gyro_model)

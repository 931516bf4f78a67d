# gyro_control: control laws and the state estimator (pure, real-time safe).
add_library(gyro_control src/control.cpp src/estimator.cpp src/angle_readout.cpp)
target_include_directories(gyro_control PUBLIC include)
target_link_libraries(gyro_control PUBLIC gyro_model)

# gyro_control: control laws and the state estimator (pure, real-time safe), the sample
# mode's angle read-out, and front-end mode's pure pieces: the pattern angle output, the
# re-trim fit and the loop settings.
add_library(gyro_control src/control.cpp src/estimator.cpp src/angle_readout.cpp src/pattern_angle.cpp
            src/retrim.cpp src/frontend_loops.cpp)
target_include_directories(gyro_control PUBLIC include)
target_link_libraries(gyro_control PUBLIC gyro_model)

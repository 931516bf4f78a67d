# gyro_trim: the electrostatic trim solver (bias, v_xx, v_yy, v_q) and its refusals.
add_library(gyro_trim src/trim.cpp)
target_include_directories(gyro_trim PUBLIC include)
target_link_libraries(gyro_trim PUBLIC gyro_model PRIVATE Boost::headers)

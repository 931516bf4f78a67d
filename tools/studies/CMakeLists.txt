# gyro_studies: the offline studies behind gyro-sim (the paper's figures, identification
# accuracy, trim and the Fig. 11 cases).  Pure computation over the libraries below.
add_library(gyro_studies studies.cpp)
target_include_directories(gyro_studies PUBLIC .)
target_link_libraries(gyro_studies PUBLIC gyro_model gyro_identification gyro_trim gyro_control)

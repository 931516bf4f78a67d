# gyro_records: measured records (CSV with # key=value metadata), read and written.
add_library(gyro_records src/record_io.cpp)
target_include_directories(gyro_records PUBLIC include)
target_link_libraries(gyro_records PUBLIC gyro_model)

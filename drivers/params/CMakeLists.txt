# gyro_params: configuration files (TOML) - reading, parsing, table readers and ConfigError
# naming file, line and field.  The bottom of the graph: toml++ only.
add_library(gyro_params src/config_file.cpp src/param_table.cpp)
target_include_directories(gyro_params PUBLIC include)
target_link_libraries(gyro_params PRIVATE tomlplusplus::tomlplusplus)

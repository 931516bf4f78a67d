add_executable(gyro-rt main.cpp)
target_link_libraries(gyro-rt PRIVATE gyro_runner gyro_process CLI11::CLI11 nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus)

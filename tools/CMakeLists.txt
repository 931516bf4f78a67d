# tools/: the processes and scripts over the libraries, and the offline study library.
add_subdirectory(studies)
add_subdirectory(lot)

add_executable(gyro-sim gyro-sim/main.cpp gyro-sim/lot_cmd.cpp)
target_link_libraries(gyro-sim PRIVATE gyro_studies gyro_lot Threads::Threads CLI11::CLI11 nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus)
target_compile_definitions(gyro-sim PRIVATE GYRO_HIL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_executable(gyro-hil gyro-hil/main.cpp gyro-hil/procs.cpp gyro-hil/demo.cpp gyro-hil/demo_bus.cpp gyro-hil/demo_frontend.cpp
                        gyro-hil/bench.cpp gyro-hil/latency.cpp gyro-hil/soak.cpp gyro-hil/accuracy.cpp gyro-hil/accuracy_runs.cpp)
target_link_libraries(gyro-hil PRIVATE gyro_runner gyro_emulator gyro_control gyro_bus gyro_model CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(gyro-hil PRIVATE GYRO_HIL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_subdirectory(pingpong)
# Reference frames of the C++ codec, for the DBC and diagnostics tests (tests/diag).
add_executable(codec_vectors diag/codec_vectors.cpp)
target_link_libraries(codec_vectors PRIVATE gyro_bus)

# gyro-analyze: model discrepancy analysis of measured records and bus logs.
add_executable(gyro-analyze gyro-analyze/main.cpp gyro-analyze/bus_record.cpp)
target_link_libraries(gyro-analyze PRIVATE gyro_discrepancy gyro_emulator gyro_bus CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(gyro-analyze PRIVATE GYRO_HIL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

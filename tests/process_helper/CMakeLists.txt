# gyro_process: deadline arithmetic, latency statistics, the progress file, the transport
# factory's errors, the stop signals.
find_package(Threads REQUIRED)
gyro_test(test_process_helper gyro_process)
target_link_libraries(test_process_helper PRIVATE nlohmann_json::nlohmann_json Threads::Threads)

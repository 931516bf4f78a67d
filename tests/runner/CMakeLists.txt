# gyro_runner: one test program per source (runner.cpp, bus_side.cpp, the procedures).
gyro_test(test_runner gyro_runner)
gyro_test(test_bus_side gyro_runner)
gyro_test(test_calibrate gyro_runner)
gyro_test(test_runner_trim gyro_runner)  # rt/runner/src/trim.cpp
gyro_test(test_operate gyro_runner)
gyro_test(test_procedure gyro_runner)
gyro_test(test_frontend_runner gyro_runner)
gyro_test(test_frontend_e2e gyro_runner gyro_emulator)

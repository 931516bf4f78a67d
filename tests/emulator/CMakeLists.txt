# gyro_emulator: one test program per source (emulator.cpp by topic, emulator_config.cpp)
# and the gyro-emulator process smoke test.
gyro_test(test_emulator gyro_emulator)
gyro_test(test_emulator_commands gyro_emulator)
gyro_test(test_emulator_faults gyro_emulator)
gyro_test(test_emulator_config gyro_emulator)
gyro_test(test_emulator_process gyro_emulator)
gyro_test(test_frontend_emulator gyro_emulator gyro_identification)

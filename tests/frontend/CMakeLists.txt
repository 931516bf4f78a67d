# gyro_frontend: one test program per source (plant_emulator/frontend/src).  test_board's
# capture case identifies the device from the record (gyro_identification).
gyro_test(test_period_average gyro_frontend)
gyro_test(test_demodulator gyro_frontend)
gyro_test(test_capture gyro_frontend)
gyro_test(test_board gyro_frontend gyro_identification)
gyro_test(test_board_shaping gyro_frontend gyro_trim)

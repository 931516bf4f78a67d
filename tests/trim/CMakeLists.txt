gyro_test(test_trim gyro_trim)

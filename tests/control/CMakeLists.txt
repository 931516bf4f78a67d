gyro_test(test_control gyro_studies)
gyro_test(test_estimator gyro_studies)

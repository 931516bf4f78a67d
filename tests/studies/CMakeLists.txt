gyro_test(test_fig11 gyro_studies)
gyro_test(test_integration gyro_studies)

# gyro_model's tests, one file per source (plant_emulator/model/src).
foreach(t test_device test_plant test_integrator test_electrostatics test_readout test_rotation test_config)
  gyro_test(${t} gyro_model)
endforeach()

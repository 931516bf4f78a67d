# gyro_emulator: the device on the bus (lockstep/realtime protocol, commands, faults), in
# sample mode (Emulator) and front-end mode (FrontEndEmulator over gyro_frontend's board);
# pure of clocks and sockets, stepped in process by tests.
add_library(gyro_emulator src/emulator_config.cpp src/link_faults.cpp src/emulator.cpp src/free_run.cpp
  src/frontend_emulator.cpp)
target_include_directories(gyro_emulator PUBLIC include)
target_link_libraries(gyro_emulator PUBLIC gyro_model gyro_frontend gyro_bus PRIVATE tomlplusplus::tomlplusplus)

# plant_emulator/: the device.  model is the bottom of the physics (pure, no I/O, no
# clocks); frontend is the emulated front-end board (pure); emulator puts them on the bus;
# gyro-emulator is the process.
add_subdirectory(model)
add_subdirectory(frontend)
add_subdirectory(emulator)
add_subdirectory(gyro-emulator)

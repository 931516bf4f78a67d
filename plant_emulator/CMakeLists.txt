# gyro_model: the device model.  Pure computation, no I/O, no clocks.
add_library(gyro_model
  src/device.cpp
  src/electrostatics.cpp
  src/rotation.cpp
  src/plant.cpp
  src/integrator.cpp
  src/readout.cpp
  src/config.cpp)
target_include_directories(gyro_model PUBLIC include)
target_link_libraries(gyro_model PUBLIC Eigen3::Eigen Boost::headers PRIVATE tomlplusplus::tomlplusplus)
# Boost.Odeint's steppers trip a false -Wmaybe-uninitialized in GCC 12.
set_source_files_properties(src/integrator.cpp PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)

# gyro_emulator: the device on the bus (lockstep/realtime protocol, commands, faults);
# pure of clocks and sockets, stepped in process by tests.  gyro_drivers is defined in
# drivers/ after this directory; CMake resolves target names at generate time.
add_library(gyro_emulator src/emulator.cpp src/free_run.cpp)
target_include_directories(gyro_emulator PUBLIC include)
target_link_libraries(gyro_emulator PUBLIC gyro_model gyro_drivers PRIVATE tomlplusplus::tomlplusplus)

# gyro-emulator: the process, a thin loop over a Transport.
add_executable(gyro-emulator gyro-emulator/main.cpp)
target_link_libraries(gyro-emulator PRIVATE gyro_emulator gyro_calibration CLI11::CLI11 nlohmann_json::nlohmann_json)

# Command-line behaviour of gyro-emulator (ctest -R Emulator): bad configuration gets an
# error naming file, line and field; the realtime loop runs N periods and reports them.
set(EMU_CLI ${CMAKE_CURRENT_BINARY_DIR}/emulator_cli)
file(WRITE ${EMU_CLI}/bad_mode.toml "[emulator]\nmode = \"fast\"\n")
file(WRITE ${EMU_CLI}/unknown_key.toml "[emulator]\ncontrol_rate_Hz = 200000\ncontrol_rate = 1\n")
file(WRITE ${EMU_CLI}/realtime.toml
  "[bus]\nudp_ports = [47190, 47191]\n[emulator]\nmode = \"realtime\"\ntime_scale = 0.05\n")
foreach(case "bad_mode|2: emulator.mode: must be" "unknown_key|3: emulator.control_rate: unknown key")
  string(REPLACE "|" ";" parts "${case}")
  list(GET parts 0 file)
  list(GET parts 1 what)
  add_test(NAME EmulatorCli.${file} COMMAND gyro-emulator --config ${EMU_CLI}/${file}.toml)
  set_tests_properties(EmulatorCli.${file} PROPERTIES LABELS cli
    PASS_REGULAR_EXPRESSION "gyro-emulator: error: .*${file}.toml:${what}")
endforeach()
add_test(NAME EmulatorCli.realtime_max_periods
  COMMAND gyro-emulator --config ${EMU_CLI}/realtime.toml --max-periods 500)
set_tests_properties(EmulatorCli.realtime_max_periods PROPERTIES LABELS cli TIMEOUT 30
  PASS_REGULAR_EXPRESSION "\"periods\": 500,.*\"stop_reason\": \"max periods\"")

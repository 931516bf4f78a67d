# gyro-emulator: the process, a thin loop over a Transport.
add_executable(gyro-emulator main.cpp)
target_link_libraries(gyro-emulator PRIVATE gyro_emulator gyro_process gyro_records CLI11::CLI11 nlohmann_json::nlohmann_json)

# Command-line behaviour of gyro-emulator (ctest -R Emulator): bad configuration gets an
# error naming file, line and field; the realtime loop runs N periods and reports them.
set(EMU_CLI ${CMAKE_CURRENT_BINARY_DIR}/emulator_cli)
file(WRITE ${EMU_CLI}/bad_mode.toml "[loop]\nmode = \"fast\"\n")
file(WRITE ${EMU_CLI}/unknown_key.toml "[emulator]\nnoise_m = 1e-9\nnoise = 1\n")
file(WRITE ${EMU_CLI}/realtime.toml
  "[bus]\nudp_ports = [47190, 47191]\n[loop]\nmode = \"realtime\"\ntime_scale = 0.05\n")
# Through tests/cli/expect.py: the exit code is checked as well as the output (2 for a
# bad configuration, 0 for a clean stop), with a timeout of its own.
set(EMU_EXPECT /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/cli/expect.py --timeout 25)
foreach(case "bad_mode|2: loop.mode: must be" "unknown_key|3: emulator.noise: unknown key")
  string(REPLACE "|" ";" parts "${case}")
  list(GET parts 0 file)
  list(GET parts 1 what)
  add_test(NAME EmulatorCli.${file} COMMAND ${EMU_EXPECT} --rc 2
           --stderr "gyro-emulator: error: .*${file}.toml:${what}"
           -- $<TARGET_FILE:gyro-emulator> --config ${EMU_CLI}/${file}.toml)
  set_tests_properties(EmulatorCli.${file} PROPERTIES LABELS cli TIMEOUT 30)
endforeach()
add_test(NAME EmulatorCli.realtime_max_periods
  COMMAND ${EMU_EXPECT} --rc 0 --stdout "\"periods\": 500,.*\"stop_reason\": \"max periods\""
          -- $<TARGET_FILE:gyro-emulator> --config ${EMU_CLI}/realtime.toml --max-periods 500)
set_tests_properties(EmulatorCli.realtime_max_periods PROPERTIES LABELS cli TIMEOUT 30)

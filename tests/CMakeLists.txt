include(GoogleTest)

function(gyro_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit)
endfunction()

gyro_test(test_model gyro_model)
gyro_test(test_identification gyro_studies)
gyro_test(test_trim_control gyro_studies)
gyro_test(test_drivers gyro_bus)
gyro_test(test_estimator gyro_studies)
gyro_test(test_runner gyro_runner)
gyro_test(test_emulator gyro_emulator)
gyro_test(test_discrepancy gyro_discrepancy gyro_emulator)
gyro_test(test_rt_alloc gyro_runner gyro_emulator)
gyro_test(test_sanitize_canary)
add_subdirectory(process_helper)
if(GYRO_SANITIZE)
  target_compile_definitions(test_sanitize_canary PRIVATE GYRO_SANITIZE=1)
endif()

# The library graph: includes and links follow README.md's library table (and the check
# catches injected violations).
add_test(NAME layering COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_layers.py
         ${PROJECT_SOURCE_DIR} --self-test)
set_tests_properties(layering PROPERTIES LABELS unit TIMEOUT 60)

# Command-line behaviour of gyro-sim: bad configuration gets a clear error naming the field.
set(BAD ${CMAKE_CURRENT_SOURCE_DIR}/data/bad)
foreach(case negative_mass:m_kg zero_gap:d_m nan_stiffness:kn_N_per_m unknown_key:kn_N_per_mm)
  string(REPLACE ":" ";" parts ${case})
  list(GET parts 0 file)
  list(GET parts 1 field)
  add_test(NAME cli_bad_config_${file} COMMAND gyro-sim scenario ${BAD}/${file}.toml)
  set_tests_properties(cli_bad_config_${file} PROPERTIES LABELS cli
    PASS_REGULAR_EXPRESSION "gyro-sim: error: .*${field}")
endforeach()
add_test(NAME cli_missing_config COMMAND gyro-sim scenario ${BAD}/does_not_exist.toml)
set_tests_properties(cli_missing_config PROPERTIES LABELS cli PASS_REGULAR_EXPRESSION "cannot open")
# The paper study end to end, with its JSON report checked by an independent reader.
add_test(NAME cli_paper_report
  COMMAND ${CMAKE_COMMAND} -E env /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_paper_report.py
          $<TARGET_FILE:gyro-sim> ${CMAKE_CURRENT_BINARY_DIR}/paper_report)
set_tests_properties(cli_paper_report PROPERTIES LABELS cli TIMEOUT 600)
add_subdirectory(bench)
add_subdirectory(vcan)
gyro_test(test_socketcan gyro_bus)

# DBC and diagnostics tools against the C++ codec; the bare UDP ping-pong peer.
add_test(NAME dbc COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/diag/test_dbc.py
         $<TARGET_FILE:codec_vectors>)
add_test(NAME diag_tools COMMAND /usr/bin/python3
         ${CMAKE_CURRENT_SOURCE_DIR}/diag/test_diag_tools.py $<TARGET_FILE:codec_vectors>)
set_tests_properties(dbc diag_tools PROPERTIES LABELS unit TIMEOUT 180)
add_test(NAME udp_pingpong_smoke COMMAND udp_pingpong 2000)
set_tests_properties(udp_pingpong_smoke PROPERTIES LABELS unit
  PASS_REGULAR_EXPRESSION "\"round_trips_per_s\": [0-9]")
# Process tier: emulator and runner as two processes over the UDP bus, calibrate -> trim
# -> operate with the 1 % perturbation; exits non-zero unless the angle is within 1 %.
add_test(NAME demo_udp COMMAND gyro-hil demo --out ${CMAKE_CURRENT_BINARY_DIR}/demo_udp)
set_tests_properties(demo_udp PROPERTIES LABELS process TIMEOUT 600)
add_test(NAME bench_udp_smoke COMMAND gyro-hil bench --transport udp --periods 20000
         --out ${CMAKE_CURRENT_BINARY_DIR}/bench_udp)
set_tests_properties(bench_udp_smoke PROPERTIES LABELS process TIMEOUT 300
  PASS_REGULAR_EXPRESSION "ratio: [0-9.]+ x the ping-pong")
# Realtime mode: both processes paced on CLOCK_MONOTONIC beside cyclictest (short run).
add_test(NAME latency_smoke COMMAND gyro-hil latency --period-us 200 --seconds 1
         --out ${CMAKE_CURRENT_BINARY_DIR}/latency)
set_tests_properties(latency_smoke PROPERTIES LABELS latency TIMEOUT 120
  PASS_REGULAR_EXPRESSION "gyro-rt +[0-9.]+ +[0-9.]+ +[0-9.]+")
# Reliability: libFuzzer targets and the sanitized re-run of the unit and process
# tests, each in its own nested build tree (the nested builds do not add these two tests).
add_subdirectory(fuzz)
add_subdirectory(sanitize)
# Reliability: the fault-injection matrix over the UDP bus, one test per case
# (tests/process/fault_matrix.py --list; table in README "Reliability: fault matrix and
# soak"), and a short soak (the 10^7-period one: gyro-hil soak --periods 10000000).
foreach(case emulator_killed_operate emulator_killed_calibrate emulator_restarted runner_killed drop_1pct drop_10pct
        drop_burst_100 silence_beyond_deadline delayed duplicate_reorder corrupted wrong_length
        unknown_ids nan_out_of_range voltage_limit trim_margin command_states
        error_frames_bus_off flood_third_node)
  add_test(NAME fault_${case} COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/process/fault_matrix.py
           ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR} --case ${case} --out ${CMAKE_CURRENT_BINARY_DIR}/fault_matrix)
  set_tests_properties(fault_${case} PROPERTIES LABELS process TIMEOUT 240)
endforeach()
add_test(NAME soak_udp_short COMMAND gyro-hil soak --periods 200000 --progress-s 2
         --out ${CMAKE_CURRENT_BINARY_DIR}/soak_short)
set_tests_properties(soak_udp_short PROPERTIES LABELS process TIMEOUT 300)
# Discrepancy analysis: hidden effects in emulator records, as CSV
# (gyro-emulator --record-csv) and as candump logs of a calibration over the UDP bus
# (gyro-hil record), analysed by gyro-analyze and checked against the truth; bad input;
# and the 0.2 s / 200 kHz benchmark record.
foreach(case csv_none csv_anisodamping csv_cubic csv_drift csv_nldamping csv_aniso_cubic
        csv_drift_nldamping bus_none bus_anisodamping bus_cubic_drift bench_0p2s)
  add_test(NAME analyze_${case} COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/analyze/discrepancy_cli.py
           ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR} --case ${case} --out ${CMAKE_CURRENT_BINARY_DIR}/analyze)
  set_tests_properties(analyze_${case} PROPERTIES LABELS cli TIMEOUT 300)
endforeach()
set_tests_properties(analyze_bus_none analyze_bus_anisodamping analyze_bus_cubic_drift PROPERTIES LABELS process)
add_test(NAME analyze_bad_input COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/analyze/bad_input.py
         ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/analyze_bad_input)
set_tests_properties(analyze_bad_input PROPERTIES LABELS cli TIMEOUT 300)

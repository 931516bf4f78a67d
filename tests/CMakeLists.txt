include(GoogleTest)

function(gyro_test name)
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARGN} GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit TIMEOUT 120)
endfunction()

# Process and CLI tests run through tests/cli/expect.py, which checks the exit code of
# what it starts *and* its output (PASS_REGULAR_EXPRESSION alone drops the exit code:
# a crashed program whose output matched would pass), with a timeout of its own.
set(EXPECT /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/expect.py)

# A case list written once, in the script that runs the cases: `SCRIPT BUILD SOURCE
# --list` prints one name a line and needs no build (run at configure time; CMake
# re-runs when the script changes).
function(gyro_case_list script out)
  execute_process(COMMAND /usr/bin/python3 ${script} ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR} --list
                  OUTPUT_VARIABLE text RESULT_VARIABLE rc ERROR_VARIABLE err)
  string(STRIP "${text}" text)
  if(NOT rc EQUAL 0 OR text STREQUAL "")
    message(FATAL_ERROR "${script} --list failed (${rc}): ${err}")
  endif()
  string(REPLACE "\n" ";" cases "${text}")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${script})
  set(${out} ${cases} PARENT_SCOPE)
endfunction()

# Unit tests of the model, calibration, control and studies, one folder per library and
# one file per source file.
add_subdirectory(model)
add_subdirectory(identification)
add_subdirectory(trim)
add_subdirectory(records)
add_subdirectory(discrepancy)
add_subdirectory(lot)
add_subdirectory(control)
add_subdirectory(studies)
gyro_test(test_rt_alloc gyro_runner gyro_emulator gyro_frontend)
target_include_directories(test_rt_alloc PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})  # runner/frontend_script.hpp
add_subdirectory(bus)       # one file per drivers/bus source, test_lockstep, test_socketcan
add_subdirectory(runner)    # one test program per rt/runner source
add_subdirectory(emulator)  # ... per plant_emulator/emulator source
add_subdirectory(frontend)  # ... per plant_emulator/frontend source
gyro_test(test_sanitize_canary)
add_subdirectory(process_helper)

# The library graph: includes and links follow README.md's library table (and the check
# catches injected violations).
add_test(NAME layering COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_layers.py
         ${PROJECT_SOURCE_DIR} --self-test)
set_tests_properties(layering PROPERTIES LABELS unit TIMEOUT 60)
# No function over 80 lines in the libraries and tools (long commands become named steps).
add_test(NAME function_length COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/style/check_function_length.py
         ${PROJECT_SOURCE_DIR} --limit 80)
set_tests_properties(function_length PROPERTIES LABELS unit TIMEOUT 60)

# Command-line behaviour on bad configuration: exit code 2 AND an error naming the file,
# line and field (tests/cli/expect.py checks both; a crash printing the words fails).
set(BAD ${CMAKE_CURRENT_SOURCE_DIR}/data/bad)
set(HIL_TOML ${PROJECT_SOURCE_DIR}/config/gyro-hil.toml)
foreach(case negative_mass:m_kg zero_gap:d_m nan_stiffness:kn_N_per_m unknown_key:kn_N_per_mm)
  string(REPLACE ":" ";" parts ${case})
  list(GET parts 0 file)
  list(GET parts 1 field)
  add_test(NAME cli_bad_config_${file} COMMAND ${EXPECT} --rc 2 --stderr "gyro-sim: error: .*${file}.toml:[0-9]+: .*${field}"
           -- $<TARGET_FILE:gyro-sim> scenario ${BAD}/${file}.toml)
  add_test(NAME cli_bad_config_emulator_${file} COMMAND ${EXPECT} --rc 2 --stderr "gyro-emulator: error: .*${file}.toml:[0-9]+: .*${field}"
           -- $<TARGET_FILE:gyro-emulator> --config ${BAD}/${file}.toml)
  add_test(NAME cli_bad_config_rt_${file} COMMAND ${EXPECT} --rc 2 --stderr "gyro-rt: error: .*${file}.toml:[0-9]+: .*${field}"
           -- $<TARGET_FILE:gyro-rt> --config ${BAD}/${file}.toml)
  set_tests_properties(cli_bad_config_${file} cli_bad_config_emulator_${file} cli_bad_config_rt_${file}
    PROPERTIES LABELS cli)
endforeach()
add_test(NAME cli_missing_config COMMAND ${EXPECT} --rc 2 --stderr "does_not_exist.toml: cannot open"
         -- $<TARGET_FILE:gyro-sim> scenario ${BAD}/does_not_exist.toml)
add_test(NAME cli_missing_config_rt COMMAND ${EXPECT} --rc 2 --stderr "does_not_exist.toml: cannot open"
         -- $<TARGET_FILE:gyro-rt> --config ${BAD}/does_not_exist.toml)
# --set: typed and checked by the same tables, errors naming the argument and the key.
add_test(NAME cli_set_range_rt COMMAND ${EXPECT} --rc 2
         --stderr "--set runner.trim_margin_N_per_m=-1: runner.trim_margin_N_per_m: must be > 0"
         -- $<TARGET_FILE:gyro-rt> --config ${HIL_TOML} --set runner.trim_margin_N_per_m=-1)
add_test(NAME cli_set_unknown_key_rt COMMAND ${EXPECT} --rc 2 --stderr "--set runner.bogus=1: runner.bogus: unknown key"
         -- $<TARGET_FILE:gyro-rt> --config ${HIL_TOML} --set runner.bogus=1)
add_test(NAME cli_set_syntax_rt COMMAND ${EXPECT} --rc 2 --stderr "--set runner: expected table.key=value"
         -- $<TARGET_FILE:gyro-rt> --config ${HIL_TOML} --set runner)
add_test(NAME cli_set_unknown_table_emulator COMMAND ${EXPECT} --rc 2 --stderr "--set lop.mode=realtime: lop: unknown table"
         -- $<TARGET_FILE:gyro-emulator> --config ${HIL_TOML} --set lop.mode=realtime)
add_test(NAME cli_set_type_emulator COMMAND ${EXPECT} --rc 2 --stderr "--set emulator.seed=1.5: emulator.seed: must be an integer"
         -- $<TARGET_FILE:gyro-emulator> --config ${HIL_TOML} --set emulator.seed=1.5)
add_test(NAME cli_set_choice_loop COMMAND ${EXPECT} --rc 2 --stderr "loop.mode: must be \"lockstep\" or \"realtime\""
         -- $<TARGET_FILE:gyro-emulator> --config ${HIL_TOML} --set loop.mode=fast)
add_test(NAME cli_set_sim COMMAND ${EXPECT} --rc 2 --stderr "gyro-sim: error: --set device.m_kg=0: device.m_kg: must be > 0"
         -- $<TARGET_FILE:gyro-sim> scenario ${HIL_TOML} --set device.m_kg=0)
add_test(NAME cli_set_analyze COMMAND ${EXPECT} --rc 2 --stderr "gyro-analyze: error: --set bus.sample_id=0x110: bus.sample_id: duplicate frame ID"
         -- $<TARGET_FILE:gyro-analyze> discrepancy ${HIL_TOML} --config ${HIL_TOML} --set bus.sample_id=0x110)
# gyro-hil checks the file and its --set before starting any process.
add_test(NAME cli_set_hil_demo COMMAND ${EXPECT} --rc 2 --stderr "gyro-hil: error: --set demo.operate_s=-1: demo.operate_s: must be > 0"
         -- $<TARGET_FILE:gyro-hil> demo --out ${CMAKE_CURRENT_BINARY_DIR}/cli_set_hil_demo --set demo.operate_s=-1)
add_test(NAME cli_set_hil_bench COMMAND ${EXPECT} --rc 2 --stderr "gyro-hil: error: --set runner.status_every=0: runner.status_every: must be an integer in 1"
         -- $<TARGET_FILE:gyro-hil> bench --periods 100 --out ${CMAKE_CURRENT_BINARY_DIR}/cli_set_hil_bench --set runner.status_every=0)
# Front-end mode: the bus budget is stated, and a configuration beyond bus.max_load refused
# (at 3 kHz, with the file's DeviceTruth every 200 ticks: 15 Hz, and re-trims at 50 Hz).
add_test(NAME cli_rt_frontend_budget_refused COMMAND ${EXPECT} --rc 2
         --stderr "gyro-rt: error: bus load \\(worst case, 1 Mbit/s / 5 Mbit/s\\): operate 64.7 %, transfer 37.1 % \\(limit 50 %\\): above bus.max_load"
         -- $<TARGET_FILE:gyro-rt> --config ${HIL_TOML} --set loop.link=frontend --set frontend.loop_rate_Hz=3000)
add_test(NAME cli_print_config COMMAND ${EXPECT} --rc 0 --stdout "[[]loop[]].*control_rate_Hz = 200000.0.*[[]runner[]]"
         -- $<TARGET_FILE:gyro-rt> --print-config)
set_tests_properties(cli_missing_config cli_missing_config_rt cli_set_range_rt cli_set_unknown_key_rt cli_set_syntax_rt
  cli_set_unknown_table_emulator cli_set_type_emulator cli_set_choice_loop cli_set_sim cli_set_analyze
  cli_set_hil_demo cli_set_hil_bench cli_print_config cli_rt_frontend_budget_refused PROPERTIES LABELS cli)
# The parameter tables themselves, and README.md's table generated from them.
add_executable(test_params params/test_params.cpp)
target_link_libraries(test_params PRIVATE gyro_runner gyro_emulator GTest::gtest_main)
target_compile_definitions(test_params PRIVATE GYRO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(test_params DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit TIMEOUT 120)
add_test(NAME params_readme_table COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/params/check_readme_table.py
         $<TARGET_FILE:gyro-hil> ${PROJECT_SOURCE_DIR}/README.md)
set_tests_properties(params_readme_table PROPERTIES LABELS unit TIMEOUT 60)
# The paper study end to end, with its JSON report checked by an independent reader.
add_test(NAME cli_paper_report
  COMMAND ${CMAKE_COMMAND} -E env /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_paper_report.py
          $<TARGET_FILE:gyro-sim> ${CMAKE_CURRENT_BINARY_DIR}/paper_report)
set_tests_properties(cli_paper_report PROPERTIES LABELS cli TIMEOUT 600)
add_subdirectory(bench)
add_subdirectory(vcan)

# DBC and diagnostics tools against the C++ codec; the bare UDP ping-pong peer.
add_test(NAME dbc COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/diag/test_dbc.py
         $<TARGET_FILE:codec_vectors>)
add_test(NAME diag_tools COMMAND /usr/bin/python3
         ${CMAKE_CURRENT_SOURCE_DIR}/diag/test_diag_tools.py $<TARGET_FILE:codec_vectors>)
set_tests_properties(dbc diag_tools PROPERTIES LABELS unit TIMEOUT 180)
add_test(NAME udp_pingpong_smoke COMMAND ${EXPECT} --timeout 50 --stdout "\"round_trips_per_s\": [0-9]*[1-9]"
         -- $<TARGET_FILE:udp_pingpong> 2000)
set_tests_properties(udp_pingpong_smoke PROPERTIES LABELS unit TIMEOUT 60)
# Process tier: emulator and runner as two processes over the UDP bus, calibrate -> trim
# -> operate with the 1 % perturbation; exits non-zero unless the angle is within 1 %.
add_test(NAME demo_udp COMMAND ${EXPECT} --timeout 590 --stdout "^PASS: identification ok.*runner exit 0, emulator exit 0"
         -- $<TARGET_FILE:gyro-hil> demo --out ${CMAKE_CURRENT_BINARY_DIR}/demo_udp)
set_tests_properties(demo_udp PROPERTIES LABELS process TIMEOUT 600)
# Front-end mode (docs/frontend.md): the same over the UDP bus with loop.link = "frontend";
# exits non-zero unless the identification, the verification, the angle against
# DeviceTruth (end and tracking) and the bus load counted from the log against gyro-rt's
# stated worst case all pass.
add_test(NAME demo_frontend_udp COMMAND ${EXPECT} --timeout 290
         --stdout "bus load over OPERATE \\(device time\\): gyro-rt states [0-9.]+ %.*busload.py counts [0-9.]+ %"
         --stdout "^PASS: identification ok.*verification ok, angle ok.*tracking ok.*bus load ok.*no fault, runner exit 0, emulator exit 0"
         -- $<TARGET_FILE:gyro-hil> demo --set loop.link=frontend --transport udp --out ${CMAKE_CURRENT_BINARY_DIR}/demo_frontend_udp)
set_tests_properties(demo_frontend_udp PROPERTIES LABELS process TIMEOUT 300)
# The ratio must be a positive number (not 0.00, nan or inf) and every process exit 0.
add_test(NAME bench_udp_smoke COMMAND ${EXPECT} --timeout 290
         --stdout "ratio: ([1-9][0-9]*\\.[0-9]+|0\\.[0-9]*[1-9][0-9]*) x the ping-pong"
         --stdout "bench: PASS \\(ratio ok, exit codes runner 0, emulator 0, ping-pong 0 0\\)"
         -- $<TARGET_FILE:gyro-hil> bench --transport udp --periods 20000 --out ${CMAKE_CURRENT_BINARY_DIR}/bench_udp)
set_tests_properties(bench_udp_smoke PROPERTIES LABELS process TIMEOUT 300)
# Realtime mode: both processes paced on CLOCK_MONOTONIC beside cyclictest (short run).
add_test(NAME latency_smoke COMMAND ${EXPECT} --timeout 110
         --stdout "gyro-rt +[0-9.]+ +[0-9.]+ +[0-9.]+" --stdout "gyro-emulator +[0-9.]+ +[0-9.]+ +[0-9.]+"
         --stdout "latency: PASS"
         -- $<TARGET_FILE:gyro-hil> latency --period-us 200 --seconds 1 --out ${CMAKE_CURRENT_BINARY_DIR}/latency)
set_tests_properties(latency_smoke PROPERTIES LABELS latency TIMEOUT 120)
# Front-end mode against an independent front end written from docs/frontend.md alone
# (tests/frontend_py): its offline checks, and gyro-rt calibrating, trimming and
# operating it over the UDP bus in lockstep (identified h and alpha, the trim's residual
# and the angle against the front end's truth; both exit codes; a hang fails).
add_test(NAME frontend_py_offline COMMAND ${EXPECT} --timeout 110 --stdout "^OK"
         -- /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/frontend_py/test_independent_frontend.py)
set_tests_properties(frontend_py_offline PROPERTIES LABELS unit TIMEOUT 120)
add_test(NAME frontend_py_gyro_rt COMMAND ${EXPECT} --timeout 290 --stdout "^frontend_gyro_rt: PASS"
         -- /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/frontend_py/run_gyro_rt_frontend.py
         $<TARGET_FILE:gyro-rt> ${PROJECT_SOURCE_DIR}/config/gyro-hil.toml
         ${CMAKE_CURRENT_BINARY_DIR}/frontend_py)
# The same with the front end losing one ISO-TP segment of the first record's block 2:
# gyro-rt must ask for that block again (RequestBlocks) and still pass.
add_test(NAME frontend_py_gyro_rt_lost_segment COMMAND ${EXPECT} --timeout 290 --stdout "^frontend_gyro_rt: PASS"
         -- /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/frontend_py/run_gyro_rt_frontend.py
         $<TARGET_FILE:gyro-rt> ${PROJECT_SOURCE_DIR}/config/gyro-hil.toml
         ${CMAKE_CURRENT_BINARY_DIR}/frontend_py_lost_segment --drop-segment 40)
set_tests_properties(frontend_py_gyro_rt frontend_py_gyro_rt_lost_segment PROPERTIES LABELS process TIMEOUT 300)
# Front-end mode in true real time (time scale 1, the 500 us loop period) beside
# cyclictest: the runner must reach OPERATE and stay there, the emulator stay within half
# a core; and the CPU check must be able to fail.  The 60 s run is `gyro-hil latency
# --set loop.link=frontend` (docs/results.md).
add_test(NAME latency_frontend_smoke COMMAND ${EXPECT} --timeout 80
         --stdout "gyro-rt +[0-9.]+ +[0-9.]+ +[0-9.]+ +[0-9.]+ +[0-9.]+ +[0-9]+ periods, [0-9]+ overruns"
         --stdout "gyro-emulator +[0-9.]+ +[0-9.]+ +[0-9.]+ +[0-9.]+ +[0-9.]+ +[0-9]+ periods, [0-9]+ overruns"
         --stdout "final OPERATE, operated" --stdout "latency: emulator CPU [0-9.]+ s per device s <= 0.5"
         --stdout "latency: PASS"
         -- $<TARGET_FILE:gyro-hil> latency --set loop.link=frontend --seconds 5 --out ${CMAKE_CURRENT_BINARY_DIR}/latency_frontend)
add_test(NAME latency_frontend_cpu_limit COMMAND ${EXPECT} --rc 1 --timeout 80
         --stdout "latency: emulator CPU [0-9.]+ s per device s NOT <= 1e-05" --stdout "latency: FAIL"
         -- $<TARGET_FILE:gyro-hil> latency --set loop.link=frontend --seconds 3 --max-cpu 1e-5
            --out ${CMAKE_CURRENT_BINARY_DIR}/latency_frontend_cpu)
set_tests_properties(latency_frontend_smoke latency_frontend_cpu_limit PROPERTIES LABELS latency TIMEOUT 90 RUN_SERIAL ON)
add_test(NAME cli_latency_frontend_period COMMAND ${EXPECT} --rc 2
         --stderr "gyro-hil: error: --period-us 100.000000: front-end mode runs at 1/frontend.loop_rate_Hz = 500.000000 us"
         -- $<TARGET_FILE:gyro-hil> latency --set loop.link=frontend --period-us 100 --out ${CMAKE_CURRENT_BINARY_DIR}/cli_latency_fe)
set_tests_properties(cli_latency_frontend_period PROPERTIES LABELS cli TIMEOUT 60)
# Accuracy, in process (lockstep): front-end mode against sample mode on the paper's
# device under 1000 deg/s + 200 deg/s at 10 Hz with the 1 % at 0.5 s, and the front end
# under a 1 %/10 s drift of h with and without the re-trim.  The checks are the
# command's, at their targets (front end: angle error at 1 s <= 0.1 %, max |phi - truth|
# after 10 ms <= 0.2 deg; drift: u_Q's 2theta part at the end, re-trim / none <= 0.2;
# --strict-sample: the sample mode's max |phi - truth| <= 0.2 deg too).  This is noise
# seed 1; accuracy_seeds below runs 16.
add_test(NAME accuracy_frontend_vs_sample COMMAND ${EXPECT} --timeout 170
         --stdout "front end: operated to the end in OPERATE" --stdout "ok +drift: u_Q's 2theta part"
         --stdout "ok +sample: max" --stdout "accuracy: PASS"
         -- $<TARGET_FILE:gyro-hil> accuracy --strict-sample
            --out ${CMAKE_CURRENT_BINARY_DIR}/accuracy)
set_tests_properties(accuracy_frontend_vs_sample PROPERTIES LABELS accuracy TIMEOUT 180)
# The front end over noise seeds 1-16, both ways it gives its angle: stamped (the default)
# must meet both targets on every seed; predicted to the tick's end, the angle target and
# a regression bound (0.24 deg) on max |phi - truth| (13 of 16 meet 0.2 deg: the other
# three miss it within 3 ticks of the step, docs/results.md).
add_test(NAME accuracy_seeds COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/accuracy_seeds.py
         $<TARGET_FILE:gyro-hil> ${CMAKE_CURRENT_BINARY_DIR}/accuracy_seeds 16)
set_tests_properties(accuracy_seeds PROPERTIES LABELS accuracy TIMEOUT 240)
# accuracy --frames: the per-tick CSV reproduces the report's max |phi - truth| (0.1 s).
add_test(NAME accuracy_frames_csv COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/cli/accuracy_frames.py
         $<TARGET_FILE:gyro-hil> ${CMAKE_CURRENT_BINARY_DIR}/accuracy_frames)
set_tests_properties(accuracy_frames_csv PROPERTIES LABELS accuracy TIMEOUT 120)
# Reliability: libFuzzer targets and the sanitized re-run of the unit and process
# tests, each in its own nested build tree (the nested builds do not add these two tests).
add_subdirectory(fuzz)
add_subdirectory(sanitize)
# Reliability: the fault-injection matrix over the UDP bus, one test per case
# (tests/process/fault_matrix.py --list; table in README "Reliability: fault matrix and
# soak"), and a short soak (the 10^7-period one: gyro-hil soak --periods 10000000).
# Each case checks every process's exit code and fails on a hang (fault_matrix.py).
gyro_case_list(${CMAKE_CURRENT_SOURCE_DIR}/process/fault_matrix.py FAULT_CASES)
foreach(case ${FAULT_CASES})
  add_test(NAME fault_${case} COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/process/fault_matrix.py
           ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR} --case ${case} --out ${CMAKE_CURRENT_BINARY_DIR}/fault_matrix)
  set_tests_properties(fault_${case} PROPERTIES LABELS process TIMEOUT 240)
endforeach()
add_test(NAME soak_udp_short COMMAND ${EXPECT} --timeout 290 --stdout "^soak: PASS"
         -- $<TARGET_FILE:gyro-hil> soak --periods 200000 --progress-s 2 --out ${CMAKE_CURRENT_BINARY_DIR}/soak_short)
set_tests_properties(soak_udp_short PROPERTIES LABELS process TIMEOUT 300)
# Discrepancy analysis: hidden effects in emulator records, as CSV
# (gyro-emulator --record-csv) and as candump logs of a calibration over the UDP bus
# (gyro-hil record), analysed by gyro-analyze and checked against the truth; bad input;
# and the 0.2 s / 200 kHz benchmark record.
# The bus_* cases run the two processes (process label), the others the emulator alone.
gyro_case_list(${CMAKE_CURRENT_SOURCE_DIR}/analyze/discrepancy_cli.py ANALYZE_CASES)
foreach(case ${ANALYZE_CASES})
  add_test(NAME analyze_${case} COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/analyze/discrepancy_cli.py
           ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR} --case ${case} --out ${CMAKE_CURRENT_BINARY_DIR}/analyze)
  set_tests_properties(analyze_${case} PROPERTIES LABELS cli TIMEOUT 300)
  if(case MATCHES "^bus_")
    set_tests_properties(analyze_${case} PROPERTIES LABELS process)
  endif()
endforeach()
add_test(NAME analyze_bad_input COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/analyze/bad_input.py
         ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/analyze_bad_input)
set_tests_properties(analyze_bad_input PROPERTIES LABELS cli TIMEOUT 300)

# A hang fails every test: any test defined here without a TIMEOUT gets one (the
# subdirectories set their own; gtest cases get theirs in gyro_test).
get_property(_gyro_tests DIRECTORY PROPERTY TESTS)
foreach(t ${_gyro_tests})
  get_test_property(${t} TIMEOUT _gyro_timeout)
  if(NOT _gyro_timeout)
    set_tests_properties(${t} PROPERTIES TIMEOUT 120)
  endif()
endforeach()

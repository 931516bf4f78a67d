# libFuzzer targets.  Two roles:
#  - in the nested clang tree (-DGYRO_FUZZ=ON, made by run-fuzz.sh): the fuzz executables;
#  - in the normal build: the CTest test `fuzz` (label fuzz), which configures and builds
#    that tree in ${CMAKE_BINARY_DIR}/fuzz-build, runs each target for a few seconds over
#    its seed corpus and replays every saved crash in regressions/<target>/.
set(GYRO_FUZZ_TARGETS fuzz_codec fuzz_cannelloni fuzz_candump fuzz_csv_record fuzz_config)

if(GYRO_FUZZ)
  foreach(t ${GYRO_FUZZ_TARGETS})
    add_executable(${t} ${t}.cpp)
    target_link_options(${t} PRIVATE -fsanitize=fuzzer)
  endforeach()
  target_link_libraries(fuzz_codec PRIVATE gyro_bus)
  target_link_libraries(fuzz_cannelloni PRIVATE gyro_bus)
  target_link_libraries(fuzz_candump PRIVATE gyro_bus)
  target_link_libraries(fuzz_csv_record PRIVATE gyro_records)
  target_link_libraries(fuzz_config PRIVATE gyro_emulator gyro_runner)
  add_custom_target(fuzz_all DEPENDS ${GYRO_FUZZ_TARGETS})
elseif(GYRO_RELIABILITY_TIERS AND NOT GYRO_SANITIZE)
  set(GYRO_FUZZ_SECONDS 8 CACHE STRING "Seconds each libFuzzer target runs in the CTest test")
  add_test(NAME fuzz
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run-fuzz.sh --src ${PROJECT_SOURCE_DIR}
            --build ${CMAKE_BINARY_DIR}/fuzz-build --seconds ${GYRO_FUZZ_SECONDS})
  # RUN_SERIAL: its clang build takes both cores for minutes, which starved the vcan
  # tier's emulated VM (the demo there timed out) when the two overlapped.
  set_tests_properties(fuzz PROPERTIES LABELS fuzz TIMEOUT 1500 RUN_SERIAL TRUE)
endif()

# The unit and process tests again under AddressSanitizer and UndefinedBehaviorSanitizer:
# the CTest test `sanitize` (label sanitize) configures and builds
# ${CMAKE_BINARY_DIR}/asan-build with -DGYRO_SANITIZE=ON and runs its unit and process
# tests there.  Not added inside the nested sanitized or fuzz trees (no recursion).
# RUN_SERIAL: its build takes both cores, which would starve the vcan VM and the timing
# of the process tests running beside it.
if(GYRO_RELIABILITY_TIERS AND NOT GYRO_SANITIZE AND NOT GYRO_FUZZ)
  add_test(NAME sanitize
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run-sanitized.sh --src ${PROJECT_SOURCE_DIR}
            --build ${CMAKE_BINARY_DIR}/asan-build)
  set_tests_properties(sanitize PROPERTIES LABELS sanitize TIMEOUT 3000 RUN_SERIAL TRUE)
endif()

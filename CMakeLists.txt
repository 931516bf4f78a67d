cmake_minimum_required(VERSION 3.22)
project(gyro_hil VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()
add_compile_options(-Wall -Wextra -Wpedantic)

# Sanitized build (tests/sanitize/run-sanitized.sh): AddressSanitizer + UBSan on every
# target, an undefined-behaviour finding aborts the test that hit it.
option(GYRO_SANITIZE "Build with -fsanitize=address,undefined (tests/sanitize)" OFF)
if(GYRO_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined -fno-omit-frame-pointer
                   -fno-sanitize-recover=undefined)
  # Tests that also state a CPU budget (the emulator's CPU per device second) skip that
  # one figure here: the instrumented code runs several times slower by design.
  add_compile_definitions(GYRO_SANITIZE=1)
endif()
# libFuzzer targets (tests/fuzz/run-fuzz.sh; clang only): the libraries get the fuzzer's
# coverage instrumentation, ASan and UBSan; the fuzz executables link the libFuzzer main.
option(GYRO_FUZZ "Build the libFuzzer targets in tests/fuzz (clang)" OFF)
# The two reliability tiers (CTest sanitize and fuzz) build trees of their own and take
# most of half an hour on 2 cores, so the README's test command leaves them out; .ci/run
# runs them as its second step with -DGYRO_RELIABILITY_TIERS=ON.
option(GYRO_RELIABILITY_TIERS "Add the CTest tests sanitize and fuzz" OFF)
if(GYRO_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "GYRO_FUZZ needs clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined)
endif()

# Debian 12 packages (see tools/install-deps.sh)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Boost 1.74 REQUIRED)            # header-only: Odeint, Math (Brent), Asio
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3)
find_package(CLI11 REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(GTest REQUIRED)
find_package(benchmark REQUIRED)

# Every program lands in build/bin, so the processes find each other as siblings.
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)

enable_testing()

# Dependencies point one way: model <- calibration/control <- tools.
add_subdirectory(plant_emulator)
add_subdirectory(drivers)
add_subdirectory(calibration)
add_subdirectory(rt)
add_subdirectory(tools)
add_subdirectory(tests)

# The sanitized tree runs the unit and process tests only (tests/sanitize/run-sanitized.sh):
# the offline simulator's program (its tests are CLI tests; the lot's library is in
# test_lot), the benchmarks and the VM tier's test programs are not built there, which
# keeps .ci/run inside its time.
if(GYRO_SANITIZE)
  set_target_properties(gyro-sim gyro-bench test_socketcan_vcan test_isotp_vcan PROPERTIES EXCLUDE_FROM_ALL ON)
endif()

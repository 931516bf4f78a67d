# gyro_calibration: identification (PCA + FFT, precise ML fit, CRLB) and the
# electrostatic trim solver.  Pure computation, no I/O.
add_library(gyro_calibration
  src/spectrum.cpp
  src/identification.cpp
  src/trim.cpp
  src/record_io.cpp
  src/discrepancy.cpp)
target_include_directories(gyro_calibration PUBLIC include)
target_link_libraries(gyro_calibration PUBLIC gyro_model Eigen3::Eigen PRIVATE PkgConfig::FFTW3 Boost::headers)
if(GYRO_SANITIZE)
  # The fit's inner loop (simulate_model: RK4 over fixed-size Eigen temporaries, ~10^8
  # steps per analysis) runs 30x slower with ASan's use-after-scope poisoning of every
  # temporary, 5x without it; the rest of ASan (heap, globals, stack bounds) and UBSan
  # stay on for this file, and use-after-scope stays on everywhere else.
  set_source_files_properties(src/discrepancy.cpp PROPERTIES
    COMPILE_OPTIONS -fno-sanitize-address-use-after-scope)
endif()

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

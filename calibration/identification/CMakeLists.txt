# gyro_identification: spectra (FFTW), identification (paper PCA + FFT, two-peak, precise ML
# fit) and the Cramer-Rao bound.  Pure computation, no I/O.
add_library(gyro_identification src/spectrum.cpp src/identification.cpp)
target_include_directories(gyro_identification PUBLIC include)
target_link_libraries(gyro_identification PUBLIC gyro_model Eigen3::Eigen PRIVATE PkgConfig::FFTW3 Boost::headers)

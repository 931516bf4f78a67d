# gyro_model: the device model.  Pure computation, no I/O, no clocks; its configuration
# tables are parsed from text (gyro_params).
add_library(gyro_model
  src/device.cpp
  src/electrostatics.cpp
  src/rotation.cpp
  src/motion.cpp
  src/lawson.cpp
  src/plant.cpp
  src/integrator.cpp
  src/readout.cpp
  src/config.cpp)
target_include_directories(gyro_model PUBLIC include)
target_link_libraries(gyro_model PUBLIC gyro_params Eigen3::Eigen Boost::headers PRIVATE tomlplusplus::tomlplusplus)
# Boost.Odeint's steppers trip a false -Wmaybe-uninitialized in GCC 12.
set_source_files_properties(src/integrator.cpp PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)

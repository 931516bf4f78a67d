# gyro_drivers: CAN frames, the project's frame codec, sequence tracking, candump logs and
# the transports (UDP bus now; SocketCAN with the runtime issue).  Knows nothing of
# gyroscopes beyond the frame layout.
add_library(gyro_drivers
  src/codec.cpp
  src/bus_config.cpp
  src/sequence.cpp
  src/candump.cpp
  src/cannelloni.cpp
  src/udp_bus.cpp
  src/socketcan.cpp)
target_include_directories(gyro_drivers PUBLIC include)
find_package(Threads REQUIRED)
# gyro_model only for gyro::TableReader and gyro::ConfigError (thrown by the [bus] parser).
target_link_libraries(gyro_drivers
  PUBLIC gyro_model Boost::headers
  PRIVATE tomlplusplus::tomlplusplus Threads::Threads)

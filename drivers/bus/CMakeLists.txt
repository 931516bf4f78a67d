# gyro_bus: CAN FD frames, the project's frame codec, sequence tracking, candump logs,
# cannelloni datagrams, the [bus] configuration, the transports (in-memory, UDP,
# SocketCAN), ISO-TP messages (user space and the kernel's CAN_ISOTP) and the front
# end's record transfer.  Knows nothing of gyroscopes beyond the frame layout.
find_package(Threads REQUIRED)
add_library(gyro_bus
  src/codec.cpp
  src/bus_config.cpp
  src/bitrate.cpp
  src/sequence.cpp
  src/lockstep.cpp
  src/candump.cpp
  src/cannelloni.cpp
  src/udp_bus.cpp
  src/socketcan.cpp
  src/isotp.cpp
  src/record_transfer.cpp
  src/message_channel.cpp
  src/isotp_socket.cpp)
target_include_directories(gyro_bus PUBLIC include)
target_link_libraries(gyro_bus
  PUBLIC gyro_params Boost::headers
  PRIVATE tomlplusplus::tomlplusplus Threads::Threads)

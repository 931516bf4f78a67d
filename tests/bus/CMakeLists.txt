# gyro_bus unit tests, one file per source of drivers/bus.  One executable for the
# in-process ones (test_lockstep.cpp: the lockstep handshake rules,
# drivers/bus/src/lockstep.cpp; test_message_channel.cpp: message_channel.cpp over the
# memory bus; test_isotp_socket.cpp: isotp_socket.cpp's errors without CAN);
# test_socketcan stays its own (the vcan tier runs it inside the VM,
# tests/vcan/CMakeLists.txt: $<TARGET_FILE:test_socketcan>).
add_executable(test_bus
  test_can_frame.cpp test_codec.cpp test_codec_frontend.cpp test_bus_config.cpp test_sequence.cpp
  test_candump.cpp test_cannelloni.cpp test_udp_bus.cpp test_bitrate.cpp test_lockstep.cpp
  test_isotp.cpp test_record_transfer.cpp test_message_channel.cpp test_isotp_socket.cpp)
target_link_libraries(test_bus PRIVATE gyro_bus GTest::gtest_main)
gtest_discover_tests(test_bus DISCOVERY_TIMEOUT 60 PROPERTIES LABELS unit TIMEOUT 120)
gyro_test(test_socketcan gyro_bus)

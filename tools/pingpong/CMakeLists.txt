# udp_pingpong: a bare two-process UDP ping-pong on loopback, the physical limit that
# `gyro-hil bench --transport udp` is compared against (plain POSIX, no project code).
add_executable(udp_pingpong udp_pingpong.cpp)

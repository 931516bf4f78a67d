# gyro_frontend: the emulated front-end board (docs/frontend.md): the plant plus the
# board's read-out, PLL, demodulation, energy and quadrature loops and ring-down capture.
# Pure: no bus, no clock; gyro_emulator puts it on the bus.
add_library(gyro_frontend src/period_average.cpp src/demodulator.cpp src/capture.cpp src/board.cpp)
target_include_directories(gyro_frontend PUBLIC include)
target_link_libraries(gyro_frontend PUBLIC gyro_model)

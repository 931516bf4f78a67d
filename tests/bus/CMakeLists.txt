# gyro_bus: the lockstep handshake rules (drivers/bus/src/lockstep.cpp).
gyro_test(test_lockstep gyro_bus)

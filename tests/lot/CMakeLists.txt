gyro_test(test_lot gyro_lot)
# gyro-sim lot's command line: the embedded run, one device alone, a part of the lot,
# lot-summary, bad lot files.
add_test(NAME lot_cli COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/lot_cli.py ${PROJECT_BINARY_DIR}
         ${CMAKE_CURRENT_BINARY_DIR}/lot_cli)
set_tests_properties(lot_cli PROPERTIES LABELS cli TIMEOUT 300)
# Lot studies on a Dask cluster (tools/lot/lot_dask.py through gyro-sim lot --scheduler):
# a real dask-scheduler and two dask-workers on the loopback, started and stopped by the
# test; rows byte-identical to the embedded run, a worker SIGKILLed mid-run, an
# unreachable scheduler (exit 2 and the message), a failing batch (exit 1). Every process
# it starts has a timeout and its exit code checked. The scaling benchmark is
# tools/lot/bench_scaling.py (not a test).
add_test(NAME lot_dask COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_lot_dask.py
         $<TARGET_FILE:gyro-sim> ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/lot_dask)
set_tests_properties(lot_dask PROPERTIES LABELS process TIMEOUT 240)

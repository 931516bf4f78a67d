gyro_test(test_lot gyro_lot)
# gyro-sim lot's command line: the embedded run, one device alone, a part of the lot,
# lot-summary, bad lot files.
add_test(NAME lot_cli COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/lot_cli.py ${PROJECT_BINARY_DIR}
         ${CMAKE_CURRENT_BINARY_DIR}/lot_cli)
set_tests_properties(lot_cli PROPERTIES LABELS cli TIMEOUT 300)

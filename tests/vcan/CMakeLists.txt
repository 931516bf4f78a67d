# The real SocketCAN tier (label vcan, docs/design.md §7): SocketCanBus, candump and cansend
# on vcan0, and the kernel's ISO-TP (KernelIsoTpChannel, isotpdump).  Natively where the host kernel can make vcan, else inside the QEMU VM of
# tools/vcan/run-in-vm.sh (Debian's own kernel, plain emulation without KVM).  All
# checks run in ONE VM boot (the test vcan_tier).  It must not skip in CI: when vcan can
# be had neither way the test FAILS, unless REQUIRE_VCAN=0 (then it reports skipped).
#
#   ctest -L vcan --output-on-failure       # logs: build/tests/vcan/out/
add_executable(test_socketcan_vcan test_socketcan_vcan.cpp)
target_link_libraries(test_socketcan_vcan PRIVATE gyro_bus GTest::gtest_main)
add_executable(test_isotp_vcan test_isotp_vcan.cpp)
target_link_libraries(test_isotp_vcan PRIVATE gyro_bus GTest::gtest_main)

set(GYRO_VCAN_OUT ${CMAKE_CURRENT_BINARY_DIR}/out)
set(GYRO_RUN_IN_VM ${PROJECT_SOURCE_DIR}/tools/vcan/run-in-vm.sh)
set(GYRO_VCAN_TIER ${CMAKE_CURRENT_SOURCE_DIR}/vcan-tier.sh)
set(MKFRAME ${CMAKE_CURRENT_SOURCE_DIR}/mkframe.py)
# Checks: "NAME::COMMAND" (run by bash inside the VM, in this build folder).
set(GYRO_VCAN_CHECKS
  # The unit tests again, on a kernel with AF_CAN (their "no such interface" branch).
  "socketcan_unit_with_af_can::$<TARGET_FILE:test_socketcan>"
  # SocketCanBus on vcan0, cansend -> SocketCanBus with a frame from an independent
  # encoder, SocketCanBus -> candump -L -> read_candump_file.
  "socketcan_vcan::GYRO_VCAN_CANSEND_FRAME=$(/usr/bin/python3 ${MKFRAME} 42 1 1 0.5 -2.0 1000.0) GYRO_VCAN_CLASSIC_IFACE=vcan1 $<TARGET_FILE:test_socketcan_vcan> --gtest_output=xml:\$GYRO_VCAN_OUTDIR/test_socketcan_vcan.xml"
  # ISO-TP (docs/frontend.md §6): a 32000-byte record between two kernel CAN_ISOTP
  # sockets (the can-isotp module) with a re-request, the user-space ISO-TP against the
  # kernel's both ways, the kernel's wrong-sequence report, and isotpdump reading it.
  "isotp_vcan::$<TARGET_FILE:test_isotp_vcan> --gtest_output=xml:\$GYRO_VCAN_OUTDIR/test_isotp_vcan.xml"
  # gyro-hil demo --transport socketcan: emulator, runner and monitor on vcan0, with
  # candump -L recording beside it; the log decodes (python3-can) without CRC failures
  # and the demo's bus.log has candump's own lines.
  "demo_socketcan::bash ${CMAKE_CURRENT_SOURCE_DIR}/demo-socketcan.sh $<TARGET_FILE:gyro-hil> ${PROJECT_SOURCE_DIR} vcan0"
  # gyro-hil demo in front-end mode on vcan0 over CAN FD: the record through the
  # runner's kernel CAN_ISOTP socket, candump's log decoded (decode_candump.py and the
  # DBC; 0x700/0x701 classified as ISO-TP), isotpdump -s 701 -d 700 showing the transfer.
  "demo_frontend_socketcan::bash ${CMAKE_CURRENT_SOURCE_DIR}/demo-frontend-socketcan.sh $<TARGET_FILE:gyro-hil> ${PROJECT_SOURCE_DIR} vcan0"
  # tools/diag scripts (cansend/candump) driving gyro-emulator + gyro-rt started by hand.
  "diag_scripts_live::bash ${CMAKE_CURRENT_SOURCE_DIR}/diag-live.sh $<TARGET_FILE:gyro-emulator> $<TARGET_FILE:gyro-rt> ${PROJECT_SOURCE_DIR} vcan0"
  # A front-end capture saved by tools/diag/capture.sh (isotprecv) from a board with a
  # read-out offset: its zero takes the offset.  analyze_frontend_capture (below)
  # analyses the record on the host.
  "capture_save::bash ${CMAKE_CURRENT_SOURCE_DIR}/capture-save.sh $<TARGET_FILE:gyro-emulator> ${PROJECT_SOURCE_DIR} vcan0"
  # Fault matrix, the SocketCAN part: a cangen flood from a third node (foreign
  # ID filtered in the kernel, wrong-length frames on our IDs counted), cansend error
  # frames (counted) and bus-off (FAULT code 6, Safe 0 V drives, latched until Rearm).
  "fault_vcan_errors_busoff_flood::bash ${CMAKE_CURRENT_SOURCE_DIR}/fault-vcan.sh $<TARGET_FILE:gyro-emulator> $<TARGET_FILE:gyro-rt> ${PROJECT_SOURCE_DIR} vcan0"
)
add_test(NAME vcan_tier
  COMMAND ${CMAKE_COMMAND} -E env "GYRO_VCAN_IFACES=vcan0 vcan1:16" GYRO_VCAN_TIMEOUT=900
          ${GYRO_RUN_IN_VM} ${GYRO_VCAN_OUT} -- ${GYRO_VCAN_TIER} ${GYRO_VCAN_CHECKS})
# No COST: started first, its VM (one core of plain emulation) overlapped the rest and
# took 408 s instead of 260 s, for a total of 417 s against 403 s when it runs last.
set_tests_properties(vcan_tier PROPERTIES LABELS vcan TIMEOUT 1000 SKIP_RETURN_CODE 77)
# The capture the tier saved, analysed as it is by gyro-analyze (natively: under the VM's
# emulation the analysis alone takes a minute).
add_test(NAME analyze_frontend_capture
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tests/analyze/frontend_capture.py ${PROJECT_BINARY_DIR}
          ${GYRO_VCAN_OUT} ${CMAKE_CURRENT_BINARY_DIR}/analyze_frontend_capture)
set_tests_properties(analyze_frontend_capture PROPERTIES LABELS vcan DEPENDS vcan_tier TIMEOUT 300 SKIP_RETURN_CODE 77)

# calibration/: from a record to the device's parameters and its trim.  Pure computation;
# records reads and writes CSV records.
add_subdirectory(identification)
add_subdirectory(trim)
add_subdirectory(records)
add_subdirectory(discrepancy)

# gyro_discrepancy: what the model gets wrong, given a measured record - the extended
# model, maximum-likelihood fits, candidate selection and signatures.
add_library(gyro_discrepancy src/discrepancy.cpp)
target_include_directories(gyro_discrepancy PUBLIC include)
target_link_libraries(gyro_discrepancy PUBLIC gyro_records gyro_model Eigen3::Eigen PRIVATE gyro_identification Boost::headers)
if(GYRO_SANITIZE)
  # The fit's inner loop (simulate_model: RK4 over fixed-size Eigen temporaries, ~10^8
  # steps per analysis) runs 30x slower with ASan's use-after-scope poisoning of every
  # temporary, 5x without it; the rest of ASan (heap, globals, stack bounds) and UBSan
  # stay on for this file, and use-after-scope stays on everywhere else.
  set_source_files_properties(src/discrepancy.cpp PROPERTIES
    COMPILE_OPTIONS -fno-sanitize-address-use-after-scope)
endif()

# gyro-bench: Google Benchmark timings of the hot paths.  Not a ctest test (timings are
# not pass/fail); run it through tools/bench/run-bench.sh on a Release tree.
add_executable(gyro-bench bench_gyro.cpp)
target_link_libraries(gyro-bench PRIVATE gyro_studies gyro_frontend benchmark::benchmark)

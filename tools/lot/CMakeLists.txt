# gyro_lot: lot studies (trim yield over a fabrication spread): the lot file, one device's
# pipeline (the runner's identification, checked trim and verification; the paper's
# dual-stage control), the rows and the summary.  Pure computation; gyro-sim lot runs it
# on threads, lot_dask.py on a Dask cluster.
add_library(gyro_lot lot.cpp)
target_include_directories(gyro_lot PUBLIC .)
target_link_libraries(gyro_lot PUBLIC gyro_studies gyro_runner gyro_params)

// gyro-sim's lot commands (lot_cmd.cpp), kept out of main.cpp.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace gyro {

struct LotOptions {
  std::string lot_path, out_dir, rows_path, scheduler;
  std::vector<std::string> sets;  // --set table.key=value
  int jobs = 0;               // threads (0: every core)
  long long first = -1, count = -1;  // a part of the lot (with rows_only)
  long long device = -1;      // one device alone: its row on stdout
  int batch = 0;              // Dask: devices per task (0: the driver's default)
  bool rows_only = false, quiet = false, print_config = false;
};

int cmd_lot(const LotOptions& o);
int cmd_lot_summary(const LotOptions& o);

}  // namespace gyro

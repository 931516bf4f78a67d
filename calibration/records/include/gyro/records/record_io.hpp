// Measured records for model validation: a deflection time series with the
// known inputs (rotation rate, electrode voltages), read from a bench CSV export.
// Parsing is pure (a stream in, a value out); every malformed input is a RecordError
// whose message names the source, the line and the column.  Not real-time.
//
// CSV layout:
//   # free text, or key=value metadata (sample_rate_hz or sample_rate_Hz, mass_kg,
//   #   nominal_stiffness_N_per_m; a front-end capture's zero_x_m, zero_y_m)
//   t,x,y[,omega][,vx1,vx2,vx3,vx4,vy1,vy2,vy3,vy4]     (any order; unknown columns ignored;
//   t_s, x_m, y_m, omega_rad_per_s are the same columns by their unit-suffixed names)
//   0,1e-7,0,...
// t in s (strictly increasing), x and y in m, omega in rad/s, voltages in V.  The voltages
// (and omega) of row k act from t_k to t_{k+1} (zero-order hold), as a controller's drive does.
#pragma once

#include <iosfwd>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "gyro/model/electrostatics.hpp"

namespace gyro {

struct RecordError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct MeasuredRecord {
  std::string source;                      // file name, for messages
  std::vector<double> t_s, x_m, y_m;
  std::vector<double> omega_rad_per_s;     // empty: not given (0)
  std::vector<ElectrodeVoltages> V;        // empty: not driven (all electrodes at 0 V)
  std::map<std::string, std::string> metadata;  // '# key=value' lines
  std::vector<std::string> warnings;       // ignored columns and the like

  std::size_t size() const { return t_s.size(); }
  bool driven() const { return !V.empty(); }
  bool has_rate() const { return !omega_rad_per_s.empty(); }
  double omega(std::size_t k) const { return omega_rad_per_s.empty() ? 0.0 : omega_rad_per_s[k]; }
  // Mean sample rate (Hz) from the time column.
  double mean_rate_Hz() const;
  // Metadata value as a number; `dflt` when absent, RecordError when not a finite number.
  double meta_number(const std::string& key, double dflt) const;
  // Throws RecordError on inconsistent sizes, non-finite values, non-increasing time.
  void validate() const;
};

MeasuredRecord read_csv_record(std::istream& in, const std::string& source);
MeasuredRecord read_csv_record_file(const std::string& path);  // unreadable -> RecordError

// Writes the layout above (what read_csv_record reads back exactly: 17 significant digits).
void write_csv_record(std::ostream& out, const MeasuredRecord& r);

}  // namespace gyro

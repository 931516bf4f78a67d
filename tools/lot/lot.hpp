// Lot studies: the trim yield of a fabrication spread.  A lot file gives distributions of
// the device's parameters and a spec; device i of the lot is drawn from (seed, i) alone,
// identified from a simulated calibration record, trimmed, verified and operated with the
// libraries the runner uses (identify_precise with the runner's options, the runner's
// checked trim and its verification rule, the dual-stage controller), and gets one row.
// Pure computation: a spec and an index in, a row out, the same on any machine and in any
// batch (gyro-sim lot runs it on threads; tools/lot/lot_dask.py on a Dask cluster).
#pragma once

#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "gyro/model/device.hpp"

namespace gyro::lot {

// A parameter's distribution over the lot.
struct Dist {
  std::string kind = "fixed";  // fixed | uniform | normal
  double value = 0;            // fixed
  double lo = 0, hi = 0;       // uniform [lo, hi)
  double mean = 0, sd = 0;     // normal
};

struct Spread {
  Dist h_rel{"uniform", 0, 0.05, 0.15};    // stiffness mismatch h / kn
  Dist alpha_deg{"uniform", 0, -45, 45};   // its axis
  Dist Q{"fixed", 1e4};                    // isotropic-equivalent quality factor
  Dist damping_mismatch{"fixed", 0};       // r: tau2/tau1 = (1 + r)/(1 - r)
  Dist theta_tau_deg{"uniform", 0, -90, 90};  // the damping axes
  Dist k3_shift_rel{"fixed", 0};           // cubic spring: frequency shift at 0.1 um, (3/8) k3 A^2 / kn
  Dist gap_rel{"fixed", 0};                // electrode gap d (1 + gap_rel): moves the electrostatics
  Dist overlap_rel{"fixed", 0};            // electrode overlap g (1 + overlap_rel)
  Dist noise_m{"fixed", 1e-9};             // read-out noise (rms, position-equivalent)
};

struct Spec {
  double angle_error_max_rel = 0.01;   // |phi - ideal| / |ideal| under Fig. 11 (f)
  double residual_h_max_rel = 0.005;   // verification: residual h / kn after the trim
  double voltage_limit_V = 20.0;       // no electrode beyond this
};

struct LotSpec {
  std::string name = "lot";
  std::uint64_t seed = 1;
  std::int64_t devices = 100;
  // The device turns at this rate while it is calibrated and verified (the runner's
  // default configuration turns at 300 rad/s; the rate is estimated, not given).
  double calibration_rate_rad_per_s = 300;
  Spread spread;
  Spec spec;
  // The nominal design (the lot file's [device] and [electrodes], the paper's device by
  // default): its m, kn and electrodes are what the runner assumes; the spread moves the
  // true device away from it.
  DeviceParams nominal = paper_device(0, 0);
  std::string source;  // the lot file, for messages
};

// Reads a lot file: [lot] name, seed, devices; [spec]; one table per distributed
// parameter ([h_rel], [alpha_deg], ...: kind, value | lo, hi | mean, sd).  Throws
// ConfigError naming file:line and table.key for a malformed value or an impossible
// distribution (a range or a mean +- 3 sd that leaves the parameter's physical domain:
// Q <= 0, a gap or overlap <= 0, |h| >= kn, noise < 0, |r| >= 1).
// `sets`: --set table.key=value overrides, checked as the file is.
LotSpec load_lot(const std::string& path, const std::vector<std::string>& sets = {});
LotSpec parse_lot(const std::string& text, const std::string& source);
// The lot file's keys with their defaults, meanings and ranges (gyro-sim lot --print-config).
void print_lot_config(std::ostream& os);

enum class Reason : std::uint8_t {
  Pass, Unphysical, IdentificationFailed, TrimRefused, VoltageRange, VerificationFailed, AngleError
};
const char* to_string(Reason r);  // "pass", "unphysical", "identification failed", ...
inline constexpr Reason kAllReasons[] = {Reason::Pass,         Reason::Unphysical,        Reason::IdentificationFailed,
                                         Reason::TrimRefused,  Reason::VoltageRange,      Reason::VerificationFailed,
                                         Reason::AngleError};

struct Drawn {
  double h_rel = 0, alpha_deg = 0, Q = 0, damping_mismatch = 0, theta_tau_deg = 0, k3_shift_rel = 0;
  double gap_rel = 0, overlap_rel = 0, noise_m = 0;
};

struct DeviceResult {
  std::int64_t index = 0;
  Drawn drawn;
  // Identification (NaN where not reached).
  double id_h_rel = 0, id_alpha_deg = 0, id_kn_N_per_m = 0, id_Q = 0;
  // Trim.
  double V_DC = 0, v_xx = 0, v_yy = 0, v_q = 0, v_max = 0, k_tuned_N_per_m = 0;
  double residual_h_rel = 0;  // verification
  double angle_error_rel = 0; // operate, Fig. 11 (f)
  Reason reason = Reason::Pass;
  std::string why;            // the failing check, in words ("" when it passes)
  bool pass() const { return reason == Reason::Pass; }
};

// Device `index` of the lot: drawn, identified, trimmed, verified, operated.  Never
// throws for a device (a failure is a result); std::invalid_argument for an index outside
// the lot.
Drawn draw_device(const LotSpec& lot, std::int64_t index);
DeviceResult run_device(const LotSpec& lot, std::int64_t index);

// The rows file: a header, then one line per device.  The row text is a pure function of
// the result (fixed precision), so any run of the same devices writes the same bytes.
void write_rows_header(std::ostream& os);
void write_row(std::ostream& os, const DeviceResult& r);
// Reads a rows file back (for lot-summary); throws std::runtime_error naming the line.
std::vector<DeviceResult> read_rows(const std::string& path);

struct Summary {
  std::int64_t devices = 0, passed = 0;
  double yield = 0, ci_lo = 0, ci_hi = 0;  // Wilson score interval, 95 %
  std::vector<std::pair<Reason, std::int64_t>> by_reason;  // every reason, in kAllReasons order
};
// Throws std::runtime_error when the rows are not exactly the lot's devices 0..n-1 once
// each (naming the missing and duplicated indices).
Summary summarize(const LotSpec& lot, const std::vector<DeviceResult>& rows);

}  // namespace gyro::lot

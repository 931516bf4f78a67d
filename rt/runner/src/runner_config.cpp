#include "gyro/runner/runner_config.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace gyro {

void validate(const RunnerConfig& cfg) {
  cfg.nominal.validate();
  if (!(cfg.control_rate_Hz > 0)) throw std::invalid_argument("runner: control_rate_Hz must be > 0");
  if (!(cfg.voltage_limit_V > 0)) throw std::invalid_argument("runner: voltage_limit_V must be > 0");
  // A margin <= 0 would let a trim leave the tuned stiffness at or below zero (pull-in).
  if (!(cfg.trim_margin_N_per_m > 0 && std::isfinite(cfg.trim_margin_N_per_m)))
    throw std::invalid_argument("runner: trim_margin_N_per_m must be finite and > 0");
  if (!(cfg.lockstep_retry_s >= 0)) throw std::invalid_argument("runner: lockstep_retry_s must be >= 0");
  // Checked before the cast: a huge record_s * rate as size_t is UB (and no record fits).
  const double rec_samples = std::ceil(std::max(cfg.record_s, cfg.verify_record_s) * cfg.control_rate_Hz);
  if (!(rec_samples >= 0 && rec_samples <= 1e8))
    throw std::invalid_argument("runner: record_s * control_rate_Hz must be at most 1e8 samples");
}

}  // namespace gyro

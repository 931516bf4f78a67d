// Deflect-and-release, the excitation every procedure uses (CALIBRATE pulls with x1, x2;
// TRIM's verification and OPERATE push with the feedback voltages): the deflecting force
// rises linearly over ramp_s, so the mass follows it quasi-statically instead of ringing,
// is held, then removed at once; the free vibration from there is what is measured (or,
// in OPERATE, the pattern that precesses).  Pure, real-time safe.
#pragma once

#include <algorithm>

#include "gyro/runner/procedure.hpp"

namespace gyro {

class DeflectRamp {
 public:
  // Why a hold at full force before the release: the end of the linear ramp is a kink in
  // the force, and the mass lags a ramp by a little; holding the full force for 0.2 ms
  // (about two cycles of the ~9.8 kHz resonator) lets it reach the full deflection, so the
  // release starts from the intended amplitude.  Short against the ring-down (Q ~ 1e4:
  // ~0.3 s), so it costs nothing in the record.  The value is the one the runner has
  // always used; the fits take the initial state as a nuisance, so they do not depend on it.
  static constexpr double kHoldBeforeRelease_s = 0.2e-3;

  DeflectRamp(double ramp_s, double fs_Hz, double hold_s = kHoldBeforeRelease_s)
      : ramp_n_(periods(ramp_s, fs_Hz)), release_n_(ramp_n_ + periods(hold_s, fs_Hz)) {}

  // The fraction of the full force in the n-th period of the ramp (n from 0): rises to 1
  // over ramp_s, then stays there.
  double fraction(long n) const { return std::min(1.0, static_cast<double>(n + 1) / ramp_n_); }
  // The n-th period is the release: from it on, no deflecting force.
  bool released(long n) const { return n + 1 >= release_n_; }
  long ramp_periods() const { return ramp_n_; }
  long release_periods() const { return release_n_; }

 private:
  long ramp_n_, release_n_;
};

}  // namespace gyro

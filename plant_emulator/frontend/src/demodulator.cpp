#include "gyro/frontend/demodulator.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "gyro/model/device.hpp"

namespace gyro::fe {

namespace {
constexpr double kOmegaLow = 0.8, kOmegaHigh = 1.25;  // omega_hat's range about the centre

std::size_t taps_for(double fs_Hz, double min_centre_Hz) {
  if (!(fs_Hz > 0) || !std::isfinite(fs_Hz) || !(min_centre_Hz > 0) || !std::isfinite(min_centre_Hz))
    throw std::invalid_argument("Demodulator: the inner rate and the lowest centre must be finite and > 0");
  if (min_centre_Hz > fs_Hz / 8)
    throw std::invalid_argument("Demodulator: the lowest centre must be <= inner rate / 8");
  return static_cast<std::size_t>(std::floor(fs_Hz / (kOmegaLow * min_centre_Hz))) + 2;
}
}  // namespace

double Averaged::theta_rad() const { return 0.5 * std::atan2(S_m2, R_m2); }

Averaged averaged_variables(double Cx, double Sx, double Cy, double Sy) {
  Averaged a;
  a.Cx_m = Cx;
  a.Sx_m = Sx;
  a.Cy_m = Cy;
  a.Sy_m = Sy;
  a.E_m2 = Cx * Cx + Sx * Sx + Cy * Cy + Sy * Sy;
  a.Q_m2 = 2 * (Cx * Sy - Cy * Sx);
  a.R_m2 = Cx * Cx + Sx * Sx - Cy * Cy - Sy * Sy;
  a.S_m2 = 2 * (Cx * Cy + Sx * Sy);
  a.L_m2 = 2 * (Cx * Sx + Cy * Sy);
  return a;
}

Demodulator::Demodulator(double fs_Hz, double min_centre_Hz, DemodOptions opt)
    : fs_(fs_Hz), min_centre_Hz_(min_centre_Hz), opt_(opt), avg_(taps_for(fs_Hz, min_centre_Hz)), avg2_(taps_for(fs_Hz, min_centre_Hz)) {
  if (!(opt.min_amplitude_m >= 0) || !std::isfinite(opt.min_amplitude_m) || !(opt.lock_error > 0))
    throw std::invalid_argument("Demodulator: min_amplitude_m must be >= 0 and lock_error > 0");
  if (opt.average_stages != 1 && opt.average_stages != 2)
    throw std::invalid_argument("Demodulator: average_stages must be 1 or 2");
}

bool Demodulator::set_pll(double centre_Hz, double bandwidth_Hz) {
  if (!std::isfinite(centre_Hz) || !std::isfinite(bandwidth_Hz)) return false;
  if (!(centre_Hz >= min_centre_Hz_ && centre_Hz <= fs_ / 8)) return false;
  if (!(bandwidth_Hz > 0 && bandwidth_Hz <= centre_Hz / 20)) return false;
  centre_Hz_ = centre_Hz;
  bandwidth_Hz_ = bandwidth_Hz;
  omega_c_ = 2 * kPi * centre_Hz;
  const double wn = 2 * kPi * bandwidth_Hz;
  kp_ = wn / std::sqrt(2.0);
  ki_ = 0.5 * wn * wn;
  integral_ = 0;
  omega_ = omega_c_;
  locked_ = false;
  start_tick();
  return true;
}

void Demodulator::start_tick() {
  avg_.set_window(omega_ / (2 * kPi), fs_);  // within range: omega_ is clamped
  avg2_.set_window(omega_ / (2 * kPi), fs_);
  // The FIR's zeros follow omega_hat as the averages' window does.  2 omega_hat T_s is in
  // (0, 1.96] rad (centre <= fs/8, omega_hat <= 1.25 centre), so 2 - c > 0.
  fir_c_ = 2 * std::cos(2 * omega_ / fs_);
  fir_g_ = 1.0 / (2 - fir_c_);
  const double half = 0.5 * omega_ / fs_;
  cos_half_ = std::cos(half);
  sin_half_ = std::sin(half);
  tick_max_error_ = 0;
  tick_all_signal_ = true;
  tick_sum_.setZero();
  tick_n_ = 0;
}

void Demodulator::finish_tick() {
  locked_ = tick_all_signal_ && tick_max_error_ < opt_.lock_error;
  if (tick_n_ > 0) {
    const PeriodAverage::Vec4 m = tick_sum_ / static_cast<double>(tick_n_);
    tick_av_ = averaged_variables(m[0], m[1], m[2], m[3]);
  } else {
    tick_av_ = av_;
  }
}

const Averaged& Demodulator::update(double x, double y) {
  const double c = std::cos(psi_), s = std::sin(psi_);
  PeriodAverage::Vec4 m = avg_.push(PeriodAverage::Vec4(2 * x * c, 2 * x * s, 2 * y * c, 2 * y * s));
  if (opt_.quad_notch) {  // the quadrature loop's path: the FIR's zeros at +-2 omega_hat
    const PeriodAverage::Vec4 q = (m - fir_c_ * fir1_ + fir2_) * fir_g_;
    fir2_ = fir1_;
    fir1_ = m;
    quad_av_ = averaged_variables(q[0], q[1], q[2], q[3]);
  }
  if (opt_.average_stages == 2) m = avg2_.push(m);
  if (opt_.tick_mean) {
    tick_sum_ += m;
    ++tick_n_;
  }
  av_ = averaged_variables(m[0], m[1], m[2], m[3]);
  const double a_min = opt_.min_amplitude_m;
  signal_ = av_.E_m2 >= a_min * a_min && av_.E_m2 > 0;
  if (signal_) {
    const double pd = av_.L_m2 / av_.E_m2;
    const double lo = kOmegaLow * omega_c_, hi = kOmegaHigh * omega_c_;
    // The integral is kept where omega_hat can still follow it (anti-windup at the range).
    integral_ = std::clamp(integral_ + ki_ * pd / fs_, omega_c_ - hi, omega_c_ - lo);
    omega_ = std::clamp(omega_c_ - kp_ * pd - integral_, lo, hi);
    tick_max_error_ = std::max(tick_max_error_, std::abs(pd));
  } else {
    tick_all_signal_ = false;
  }
  cos_mid_ = c * cos_half_ - s * sin_half_;
  sin_mid_ = s * cos_half_ + c * sin_half_;
  psi_ += omega_ / fs_;
  if (psi_ >= kPi) psi_ -= 2 * kPi;
  return av_;
}

}  // namespace gyro::fe

// The front end's demodulator and PLL (docs/frontend.md §3).  Pure: fed one read-out
// (x, y) per inner sample by its caller, no clock.
//
// Each inner sample k at reference phase psi_k: the products (2x cos psi, 2x sin psi,
// 2y cos psi, 2y sin psi) go through two PeriodAverages over one reference period in
// cascade (average_stages = 2), giving Cx, Sx, Cy, Sy.  Each has an exact null at
// 2 omega_hat; why two: a pattern that turns at Omega in the device frame moves the ripple
// to 2 omega +- Omega, off a single null, and one average leaves +-0.14 deg in theta and
// +-0.005 in Q/E at 300 rad/s (tests/frontend/test_board: SingleAverageLeavesARipple).
// Two make the null double (2e-5 deg).  The delay is n/2 samples an average,
// n = floor(fs / f_ref): n samples for two, within one inner sample of one period.
// The quadrature loop's input (quad_notch): Q/E from the first average followed by a
// three-tap FIR, y_k = (m_k - 2 cos(2 omega_hat T_s) m_{k-1} + m_{k-2}) / (2 - 2 cos(2 omega_hat T_s)),
// whose two zeros sit exactly at +-2 omega_hat.  With the average's own zero there it has
// the double null of the two averages, for a delay of n/2 + 1 samples instead of n: half
// the phase lag at the loop's crossover (at 1.5 kHz, 32 deg less for the paper's device at
// 7.5 kHz), so the loop can be faster.  Why the double null matters for the loop: a
// pattern turning at Omega in the device frame moves the products' ripple to
// 2 omega +- Omega, where one average's response is odd about its zero, and what leaks
// through is not a ripple but a bias: one average alone reads a turning line as a
// quadrature Q/E = Omega/omega, and the loop's answer to it drags the pattern (0.6 % of the
// angle under 1000 deg/s, tests/frontend/test_demodulator: QuadraturePathSeesNo...).  The FIR's zeros make the leak second order, as the
// second average does.  Its gain is 1 at 0 and within 2 % up to 2 kHz.
// The PLL drives L = 2(Cx Sx + Cy Sy) to 0.  For a pattern whose displacement is
// a n cos(psi - e) (phase error e), L/E = (a^2 - q^2)/(a^2 + q^2) sin 2e, about 2e: so
//     omega_hat = omega_centre - kp L/E - ki int L/E dt,
// a type-2 loop with the closed-loop polynomial s^2 + 2 kp s + 2 ki.  From the bandwidth
// B (SetPll): omega_n = 2 pi B, damping 1/sqrt(2): kp = omega_n / sqrt(2), ki = omega_n^2/2.
// The loop holds (omega_hat and its integral frozen) while sqrt(E) is below
// min_amplitude_m: there is nothing to lock to.  omega_hat is kept within
// [0.8, 1.25] x the centre.  L is pi-periodic in e: the PLL locks with e = 0 or e = pi,
// and (Cx, Cy) then points along +theta or -theta (the energy loop takes care of it).
#pragma once

#include <cstddef>

#include "gyro/frontend/period_average.hpp"

namespace gyro::fe {

// The averaged variables of docs/frontend.md §3, from Cx, Sx, Cy, Sy.
struct Averaged {
  double Cx_m = 0, Sx_m = 0, Cy_m = 0, Sy_m = 0;
  double E_m2 = 0;  // a^2 + q^2
  double Q_m2 = 0;  // 2 a q (> 0: counter-clockwise travel)
  double R_m2 = 0;  // (a^2 - q^2) cos 2 theta
  double S_m2 = 0;  // (a^2 - q^2) sin 2 theta
  double L_m2 = 0;  // the reference's phase error (a^2 - q^2) sin 2e
  double theta_rad() const;  // 1/2 atan2(S, R), mod pi
};
Averaged averaged_variables(double Cx_m, double Sx_m, double Cy_m, double Sy_m);

struct DemodOptions {
  double min_amplitude_m = 5e-9;  // below this sqrt(E) the loop holds
  double lock_error = 0.05;       // |L/E| below this a whole tick: locked (e < 1.5 deg)
  int average_stages = 2;         // one-period averages in cascade (1 or 2)
  // The telemetry's values: the mean of the averages over the tick's samples (true), or
  // the last sample's (false).  The loops always act on the per-sample averages.
  bool tick_mean = true;
  // The quadrature loop's Q/E (quad_averaged()): one average and the 2 omega_hat FIR
  // (true), or the two averages, as the telemetry (false: only to measure what it gains).
  bool quad_notch = true;
};

class Demodulator {
 public:
  // fs_Hz: the inner rate; min_centre_Hz: the lowest centre set_pll() accepts (sizes the
  // average's storage).  Allocates; throws std::invalid_argument on bad values.
  Demodulator(double fs_Hz, double min_centre_Hz, DemodOptions opt);

  // (Re)starts the PLL at centre_Hz: omega_hat = centre, integral 0; the phase goes on.
  // False (nothing changed) unless min_centre <= centre <= fs/8 and
  // 0 < bandwidth <= centre/20 (the averages' delay then costs <= 18 deg of phase margin).
  bool set_pll(double centre_Hz, double bandwidth_Hz);

  // Once a tick, before its samples: the average's window follows omega_hat.  O(n).
  void start_tick();
  // After the tick's samples: the lock flag for that tick, and tick_averaged().
  void finish_tick();
  // One inner sample.  Real-time safe.
  const Averaged& update(double x_m, double y_m);

  const Averaged& averaged() const { return av_; }
  // The quadrature loop's input (see quad_notch): the last sample's values through the
  // first average and the 2 omega_hat FIR, delay n/2 + 1 samples (with quad_notch false,
  // averaged()).
  const Averaged& quad_averaged() const { return opt_.quad_notch ? quad_av_ : av_; }
  double quad_delay_s() const {
    return opt_.quad_notch ? (avg_.delay_samples() + 1.0) / fs_ : delay_s();
  }
  // The telemetry's values (docs/frontend.md §3), set by finish_tick(): with tick_mean, the
  // mean of Cx, Sx, Cy, Sy over the tick's samples, else the last sample's.  Why a mean:
  // the two averages span two carrier periods (~0.2 ms) of a 0.5 ms tick, and their
  // samples a tick apart are independent; the mean over the tick takes in all of the
  // tick's read-out and cuts the telemetry's noise by 1.9 (1 nm: 0.14 -> 0.075 deg in
  // theta).  The 2 omega ripple is already nulled by the averages.
  const Averaged& tick_averaged() const { return tick_av_; }
  double omega_rad_s() const { return omega_; }
  double centre_Hz() const { return centre_Hz_; }
  double bandwidth_Hz() const { return bandwidth_Hz_; }
  bool locked() const { return locked_; }
  bool has_signal() const { return signal_; }  // sqrt(E) >= min_amplitude_m (last sample)
  // The reference over the hold interval that follows the last sample: cos and sin of
  // its phase at the interval's middle (psi_k + omega_hat T_s / 2).
  double cos_mid() const { return cos_mid_; }
  double sin_mid() const { return sin_mid_; }
  // The averaged values' delay behind the last sample: n/2 inner samples per average.
  double delay_s() const { return opt_.average_stages * avg_.delay_samples() / fs_; }
  // tick_averaged()'s delay behind the tick's last sample: delay_s() plus, with the tick
  // mean over K samples, (K - 1)/2 samples.  Valid after finish_tick().
  double tick_delay_s() const { return delay_s() + 0.5 * static_cast<double>(tick_n_ > 0 ? tick_n_ - 1 : 0) / fs_; }
  const PeriodAverage& average() const { return avg_; }

 private:
  double fs_, min_centre_Hz_;
  DemodOptions opt_;
  PeriodAverage avg_, avg2_;
  Averaged av_, tick_av_, quad_av_;
  // The quadrature path's FIR: the first average's last two outputs, 2 cos(2 omega_hat T_s)
  // and 1 / (2 - 2 cos(2 omega_hat T_s)), set each tick with the averages' window.
  PeriodAverage::Vec4 fir1_ = PeriodAverage::Vec4::Zero(), fir2_ = PeriodAverage::Vec4::Zero();
  double fir_c_ = 2, fir_g_ = 1;
  PeriodAverage::Vec4 tick_sum_ = PeriodAverage::Vec4::Zero();
  long tick_n_ = 0;          // samples in tick_sum_ (0 without tick_mean)
  double centre_Hz_ = 0, bandwidth_Hz_ = 0;
  double omega_c_ = 0, kp_ = 0, ki_ = 0, integral_ = 0, omega_ = 0;
  double psi_ = 0;
  double cos_half_ = 1, sin_half_ = 0;  // of omega_hat T_s / 2, set each tick
  double cos_mid_ = 1, sin_mid_ = 0;
  bool signal_ = false, locked_ = false;
  double tick_max_error_ = 0;
  bool tick_all_signal_ = true;
};

}  // namespace gyro::fe

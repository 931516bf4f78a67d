// plant_emulator/frontend/src/demodulator.cpp: the averaged variables of docs/frontend.md
// §3 and the PLL, on synthetic patterns (no plant).
#include <gtest/gtest.h>

#include <cmath>

#include "gyro/frontend/demodulator.hpp"
#include "gyro/model/device.hpp"

using namespace gyro;
using namespace gyro::fe;

namespace {
constexpr double kFs = 200e3;

// Displacement of a pattern of amplitude a, quadrature q, angle theta, at carrier phase
// phi: a n cos(phi) + q n_perp sin(phi).
Eigen::Vector2d pattern(double a, double q, double theta, double phi) {
  const double c = std::cos(theta), s = std::sin(theta);
  return {a * c * std::cos(phi) - q * s * std::sin(phi), a * s * std::cos(phi) + q * c * std::sin(phi)};
}

// Runs the demodulator on a fixed pattern at f_Hz for `ticks` ticks of 100 samples.
void run(Demodulator& d, double a, double q, double theta, double f_Hz, int ticks, double phase0 = 0.3) {
  static long k = 0;
  for (int t = 0; t < ticks; ++t) {
    d.start_tick();
    for (int i = 0; i < 100; ++i, ++k) {
      const Eigen::Vector2d p = pattern(a, q, theta, 2 * kPi * f_Hz * static_cast<double>(k) / kFs + phase0);
      d.update(p.x(), p.y());
    }
    d.finish_tick();
  }
}
}  // namespace

// The table of §3 for a pattern with phase error e: Cx = a cos(theta) cos(e) + q sin(theta)
// sin(e) and so on (x = Cx cos psi + Sx sin psi with psi = phi + e).
TEST(Demodulator, AveragedVariablesOfAnEllipse) {
  const double a = 1e-7, q = 0.3e-7, th = deg2rad(25), e = deg2rad(7);
  const double c = std::cos(th), s = std::sin(th), ce = std::cos(e), se = std::sin(e);
  const Averaged v = averaged_variables(a * c * ce + q * s * se, a * c * se - q * s * ce,
                                        a * s * ce - q * c * se, a * s * se + q * c * ce);
  const double tol = 1e-12 * a * a;
  EXPECT_NEAR(v.E_m2, a * a + q * q, tol);
  EXPECT_NEAR(v.Q_m2, 2 * a * q, tol);
  EXPECT_NEAR(v.R_m2, (a * a - q * q) * std::cos(2 * th), tol);
  EXPECT_NEAR(v.S_m2, (a * a - q * q) * std::sin(2 * th), tol);
  EXPECT_NEAR(v.L_m2, (a * a - q * q) * std::sin(2 * e), tol);
  EXPECT_NEAR(v.theta_rad(), th, 1e-12);
}

TEST(Demodulator, LocksToTheSignalAndAveragesExactly) {
  Demodulator d(kFs, 1000, DemodOptions{});
  ASSERT_TRUE(d.set_pll(9700, 200));
  const double f = 9800, a = 1e-7, q = -0.2e-7, th = deg2rad(-40);
  run(d, a, q, th, f, 40);  // 20 ms
  EXPECT_TRUE(d.locked());
  EXPECT_NEAR(d.omega_rad_s(), 2 * kPi * f, 1e-6 * 2 * kPi * f);
  const Averaged& v = d.averaged();
  EXPECT_NEAR(v.E_m2, a * a + q * q, 1e-6 * a * a);
  EXPECT_NEAR(v.Q_m2, 2 * a * q, 1e-6 * a * a);
  EXPECT_NEAR(v.theta_rad(), th, 1e-6);
  EXPECT_LT(std::abs(v.L_m2 / v.E_m2), 1e-5);
}

TEST(Demodulator, HoldsWithoutSignal) {
  Demodulator d(kFs, 1000, DemodOptions{});
  ASSERT_TRUE(d.set_pll(9700, 200));
  run(d, 1e-9, 0, 0, 9800, 10);  // 1 nm: below min_amplitude_m
  EXPECT_FALSE(d.has_signal());
  EXPECT_FALSE(d.locked());
  EXPECT_EQ(d.omega_rad_s(), 2 * kPi * 9700);
}

TEST(Demodulator, DelayIsOneAveragePeriodEach) {
  DemodOptions one;
  one.average_stages = 1;
  Demodulator d1(kFs, 1000, one), d2(kFs, 1000, DemodOptions{});
  ASSERT_TRUE(d1.set_pll(9786, 100));
  ASSERT_TRUE(d2.set_pll(9786, 100));
  const double n = std::floor(kFs / 9786);  // 20
  EXPECT_DOUBLE_EQ(d1.delay_s(), 0.5 * n / kFs);
  EXPECT_DOUBLE_EQ(d2.delay_s(), n / kFs);
}

TEST(Demodulator, RefusesBadPllSettings) {
  Demodulator d(kFs, 1000, DemodOptions{});
  ASSERT_TRUE(d.set_pll(9700, 200));
  EXPECT_FALSE(d.set_pll(900, 20));            // below the lowest centre
  EXPECT_FALSE(d.set_pll(kFs / 8 + 1, 100));   // too few samples a period
  EXPECT_FALSE(d.set_pll(9700, 0));
  EXPECT_FALSE(d.set_pll(9700, 9700 / 20.0 + 1));
  EXPECT_FALSE(d.set_pll(std::nan(""), 100));
  EXPECT_FALSE(d.set_pll(9700, kInf));
  EXPECT_EQ(d.centre_Hz(), 9700);
  EXPECT_EQ(d.bandwidth_Hz(), 200);
  DemodOptions bad;
  bad.average_stages = 3;
  EXPECT_THROW(Demodulator(kFs, 1000, bad), std::invalid_argument);
  EXPECT_THROW(Demodulator(kFs, kFs / 4, DemodOptions{}), std::invalid_argument);
}

// The quadrature loop's path (DemodOptions::quad_notch): one average and a FIR with its
// zeros at +-2 omega_hat.  On a fixed pattern it reads Q/E exactly, with a delay of
// n/2 + 1 samples (the two averages: n).
TEST(Demodulator, QuadraturePathReadsAFixedPatternWithHalfTheDelay) {
  Demodulator d(kFs, 1000, DemodOptions{});
  ASSERT_TRUE(d.set_pll(7400, 200));
  const double f = 7525, a = 1e-7, q = 0.05e-7, th = deg2rad(35);
  run(d, a, q, th, f, 40);
  ASSERT_TRUE(d.locked());
  const Averaged& v = d.quad_averaged();
  EXPECT_NEAR(v.Q_m2 / v.E_m2, 2 * a * q / (a * a + q * q), 1e-6);
  EXPECT_NEAR(v.theta_rad(), th, 1e-6);
  const double n = std::floor(kFs / (d.omega_rad_s() / (2 * kPi)));  // 26
  EXPECT_DOUBLE_EQ(d.quad_delay_s(), (0.5 * n + 1) / kFs);
  EXPECT_DOUBLE_EQ(d.delay_s(), n / kFs);
  DemodOptions off;
  off.quad_notch = false;
  Demodulator d2(kFs, 1000, off);
  EXPECT_DOUBLE_EQ(d2.quad_delay_s(), d2.delay_s());
}

// Why the FIR: a line pattern (no quadrature) turning at Omega in the device frame puts
// the products' ripple at 2 omega +- Omega, off the average's zero, where its response is
// odd about the zero: what leaks through one average is a bias of Q/E of Omega/omega,
// a quadrature that is not there (a loop acting on it drags the pattern: 0.6 % of the
// angle under 1000 deg/s with the paper's device).  The FIR's zeros at +-2 omega_hat make
// the leak second order, as a second average does, at half its delay.
TEST(Demodulator, QuadraturePathSeesNoQuadratureOnATurningPattern) {
  DemodOptions single;
  single.average_stages = 1;
  single.quad_notch = false;  // quad_averaged() is then the one average's output
  Demodulator one(kFs, 1000, single), fir(kFs, 1000, DemodOptions{});
  const double f = 7525, a = 1e-7, W = 300;  // rad/s, the pattern's turn in the device frame
  ASSERT_TRUE(one.set_pll(f, 200));
  ASSERT_TRUE(fir.set_pll(f, 200));
  double max_one = 0, max_fir = 0;
  for (long k = 0, t = 0; t < 40; ++t) {
    one.start_tick();
    fir.start_tick();
    for (int i = 0; i < 100; ++i, ++k) {
      const double ts = static_cast<double>(k) / kFs;
      const Eigen::Vector2d p = pattern(a, 0, 0.4 - W * ts, 2 * kPi * f * ts + 0.3);
      one.update(p.x(), p.y());
      fir.update(p.x(), p.y());
      if (t >= 20) {
        const Averaged& q1 = one.quad_averaged();
        const Averaged& q2 = fir.quad_averaged();
        max_one = std::max(max_one, std::abs(q1.Q_m2 / q1.E_m2));
        max_fir = std::max(max_fir, std::abs(q2.Q_m2 / q2.E_m2));
      }
    }
    one.finish_tick();
    fir.finish_tick();
  }
  const double w_ratio = W / (2 * kPi * f);  // 6.3e-3
  EXPECT_GT(max_one, 0.5 * w_ratio);  // measured: Omega / omega itself
  EXPECT_LT(max_fir, 1e-6);           // measured: 9e-8

}

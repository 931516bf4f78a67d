// plant_emulator/frontend/src/board.cpp: the emulated front-end board on the plant: the
// PLL's lock and frequency, theta against the plant's true pattern angle under rotation,
// E and Q against the orbit, the energy and quadrature loops (signs checked on the
// plant), the capture record identified, the voltages per mode, refusals.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <vector>

#include "gyro/frontend/board.hpp"
#include "gyro/identification/identification.hpp"
#include "gyro/model/electrostatics.hpp"

using namespace gyro;
using namespace gyro::fe;

namespace {

// The DC voltage table of docs/frontend.md §2.
std::array<double, 8> table(double A, double B, double vq) {
  return {A + vq, A - vq, A - vq, A + vq, B + vq, B - vq, B - vq, B + vq};
}

// The paper's device with h_rel at alpha, released from a line pattern of amplitude a at
// angle theta (at rest in the device frame).
FrontEndBoardConfig device(double h_rel, double alpha_deg, double a_m = 0, double theta_deg = 0) {
  FrontEndBoardConfig c;
  c.device = paper_device(h_rel, alpha_deg);
  c.u0 << a_m * std::cos(deg2rad(theta_deg)), a_m * std::sin(deg2rad(theta_deg)), 0, 0;
  return c;
}

Averaged averaged(const Telemetry& t) { return averaged_variables(t.Cx_m, t.Sx_m, t.Cy_m, t.Sy_m); }

// theta - ref, folded into (-pi/2, pi/2] (theta is defined mod pi).
double angle_error(double theta, double ref) { return std::remainder(theta - ref, kPi); }

// Loop gains from the force per volt G (at a bias V_DC, v_q = 0) and the frequency:
// energy da/dt = G u_E / (2 m w)  -> kp = 2 pi B / (G / 2 m w);
// quadrature dq/dt = -(G kp / m w) q  -> kp = 2 pi B m w / G;  ki puts the PI's zero at B/4.
struct Gains {
  double kpE, kiE, kpQ, kiQ, G;
};
Gains gains(const FrontEndBoard& b, double V_DC, double bwE_Hz, double bwQ_Hz) {
  const DeviceParams& p = b.config().device;
  const double G = feedback_force_map(p.el, DriveVoltages{V_DC, 0, 0, 0, 0, 0})(0, 0);
  const double w = b.omega_eff_rad_s(), m = p.m_kg;
  Gains g{};
  g.G = G;
  g.kpE = 2 * kPi * bwE_Hz * 2 * m * w / G;
  g.kiE = g.kpE * 2 * kPi * bwE_Hz / 4;
  g.kpQ = 2 * kPi * bwQ_Hz * m * w / G;
  g.kiQ = g.kpQ * 2 * kPi * bwQ_Hz / 4;
  return g;
}

// A board in Run with both loops at bias V_DC (energy loop at a_ref).
void run_loops(FrontEndBoard& b, double V_DC, double a_ref, double bwE, double bwQ) {
  ASSERT_TRUE(b.set_dc_voltages(table(V_DC, V_DC, 0)));
  ASSERT_TRUE(b.set_mode(Mode::Hold));
  const Gains g = gains(b, V_DC, bwE, bwQ);
  ASSERT_TRUE(b.set_pll(b.omega_eff_rad_s() / (2 * kPi), 200));
  ASSERT_TRUE(b.set_energy_loop(a_ref, g.kpE, g.kiE));
  ASSERT_TRUE(b.set_quad_loop(bwQ > 0, g.kpQ, g.kiQ));
  ASSERT_TRUE(b.set_mode(Mode::Run));
}

}  // namespace

TEST(FrontEndBoard, RefusesConfigurationsThatCannotRun) {
  FrontEndBoardConfig c = device(0, 0);
  const FrontEndBoard ok(c);
  EXPECT_EQ(ok.inner_per_tick(), 100);
  EXPECT_EQ(ok.mode(), Mode::Safe);
  EXPECT_DOUBLE_EQ(ok.telemetry_delay_s(), std::floor(200e3 / c.device.natural_frequency_Hz()) / 200e3);
  auto bad = [&](auto edit) {
    FrontEndBoardConfig b = c;
    edit(b);
    EXPECT_THROW(FrontEndBoard{b}, std::invalid_argument);
  };
  bad([](FrontEndBoardConfig& b) { b.loop_rate_Hz = 3000; });  // 66.7 inner samples a tick
  bad([](FrontEndBoardConfig& b) { b.inner_rate_Hz = 0; });
  bad([](FrontEndBoardConfig& b) { b.voltage_limit_V = 0; });
  bad([](FrontEndBoardConfig& b) { b.noise_m = -1; });
  bad([](FrontEndBoardConfig& b) { b.u0[0] = 3e-6; });  // outside the gap
  bad([](FrontEndBoardConfig& b) { b.demod.average_stages = 3; });
  bad([](FrontEndBoardConfig& b) { b.pll_bandwidth_Hz = 2000; });  // > centre / 20
  bad([](FrontEndBoardConfig& b) { b.capture.settle_s = 0; });
  bad([](FrontEndBoardConfig& b) { b.device.m_kg = -1; });
}

// The board's integrator (one Lawson sub-step of at most 0.35 rad per 5 us sample) against
// RKF78 at 1e-11 relative tolerance, on the nonlinear electrodes with a 3 V bias and a
// feedback voltage that changes every sample, under rotation, for 10 ms.
TEST(FrontEndBoard, IntegratorMatchesRkf78) {
  DeviceParams dev = paper_device(0.01, 30);
  dev.set_Q(1e4);
  const Plant plant(dev, RotationProfile::constant(300));
  ExponentialIntegrator fast(FrontEndBoardConfig{}.integrator);
  Integrator ref;
  State a, b;
  a << 1e-7, 0.3e-7, 0, 0;
  b = a;
  const double dt = 5e-6, w = dev.omega_n();
  double worst = 0;
  for (int k = 0; k < 2000; ++k) {
    const double t = k * dt, vx = 0.05 * std::sin(w * t), vy = 0.02 * std::cos(w * t);
    PlantInput in;
    in.V = electrode_voltages(DriveVoltages{3, 0.1, -0.1, 0.2, vx, vy});
    ASSERT_EQ(fast.advance(plant, a, t, dt, in), StepStatus::Ok);
    ASSERT_EQ(ref.advance(plant, b, t, dt, in), StepStatus::Ok);
    worst = std::max(worst, (a - b).head<2>().cwiseAbs().maxCoeff());
  }
  std::printf("board integrator vs RKF78 over 10 ms: %.2e m\n", worst);
  EXPECT_LT(worst, 1e-12);  // 1e-3 of the 1 nm read-out noise
}

// From 50 Hz off, the PLL locks within 5 ms and stays locked; its frequency is the
// device's sqrt(k_eff/m) (mechanical plus the electrodes' softening at the bias), within
// 2e-4 (the electrodes' amplitude-dependent softening at 0.1 um is 1.2e-4 at 3 V).
TEST(FrontEndBoard, PllLocksToTheDeviceFrequency) {
  for (double V : {0.0, 3.0}) {
    FrontEndBoard b(device(0, 0, 1e-7, 20));
    ASSERT_TRUE(b.set_dc_voltages(table(V, V, 0)));
    ASSERT_TRUE(b.set_mode(Mode::Hold));
    const double w = b.omega_eff_rad_s();
    ASSERT_TRUE(b.set_pll(w / (2 * kPi) + 50, 200));
    int first_lock = -1;
    bool lost = false;
    double sum = 0;
    for (int i = 0; i < 60; ++i) {
      const Telemetry t = b.tick();
      const bool locked = (t.status & kStatusPllLocked) != 0;
      if (locked && first_lock < 0) first_lock = i;
      if (first_lock >= 0 && !locked) lost = true;
      if (i >= 20) sum += t.omega_rad_s;
    }
    const double mean = sum / 40;
    std::printf("V_DC %.0f V: sqrt(k_eff/m) %.2f rad/s, PLL %.2f rad/s (%.1e), locked after %d ticks\n", V, w,
                mean, mean / w - 1, first_lock + 1);
    EXPECT_GE(first_lock, 0);
    EXPECT_LT(first_lock, 10);
    EXPECT_FALSE(lost);
    EXPECT_NEAR(mean / w, 1.0, 2e-4);
  }
}

namespace {
struct AngleErrors {
  double max_deg = 0, mean_deg = 0, rms_deg = 0, max_uncompensated_deg = 0;
};
// theta from the telemetry, compensated by its delay (theta + dtheta/dt delay, dtheta/dt =
// -Omega), against the plant's true pattern angle at the tick's end, over ticks 10..10+n.
// The truth refers to the tick before (board.hpp); a free pattern under a constant rate
// turns with the case, so it is carried to the tick's end by -Omega times that lag.
AngleErrors theta_errors(FrontEndBoard& b, int n) {
  AngleErrors e;
  double sum = 0, sum2 = 0;
  for (int i = 0; i < 10 + n; ++i) {
    const Telemetry t = b.tick();
    if (i < 10) continue;
    const double theta = averaged(t).theta_rad();
    const double truth = b.true_pattern_angle_rad() - b.Omega_rad_s() * (b.device_time_s() - b.true_pattern_time_s());
    const double err = rad2deg(angle_error(theta - b.Omega_rad_s() * b.telemetry_delay_s(), truth));
    e.max_deg = std::max(e.max_deg, std::abs(err));
    e.max_uncompensated_deg = std::max(e.max_uncompensated_deg, std::abs(rad2deg(angle_error(theta, truth))));
    sum += err;
    sum2 += err * err;
  }
  e.mean_deg = sum / n;
  e.rms_deg = std::sqrt(sum2 / n);
  return e;
}
}  // namespace

// A free pattern under 1000 deg/s (3 V bias: the nonlinear electrodes act): theta from
// the telemetry, compensated by its delay, is the plant's pattern angle within 0.05 deg.
// Without the compensation it lags by Omega * delay = 0.1 deg.
TEST(FrontEndBoard, ThetaFollowsTheTruePatternUnderRotation) {
  for (double noise : {0.0, 1e-9}) {
    FrontEndBoardConfig c = device(0, 0, 1e-7, 20);
    c.rotation = RotationProfile::constant(deg2rad(1000));
    c.noise_m = noise;
    FrontEndBoard b(c);
    ASSERT_TRUE(b.set_dc_voltages(table(3, 3, 0)));
    ASSERT_TRUE(b.set_mode(Mode::Hold));
    const AngleErrors e = theta_errors(b, 100);
    std::printf("noise %.0e m: theta - true: max %.2e deg, mean %.2e deg, rms %.2e deg a tick; "
                "uncompensated max %.3f deg (delay %.0f us)\n",
                noise, e.max_deg, e.mean_deg, e.rms_deg, e.max_uncompensated_deg, 1e6 * b.telemetry_delay_s());
    if (noise == 0) {
      EXPECT_LT(e.max_deg, 0.005);  // 1.5e-3 deg seen: the nonlinear electrodes' ripple
      EXPECT_GT(e.max_uncompensated_deg, 0.05);
    } else {
      EXPECT_LT(std::abs(e.mean_deg), 0.05);
      EXPECT_LT(e.rms_deg, 0.3);  // one tick's average of 1 nm noise at 0.1 um: about 0.15 deg
    }
  }
}

// The telemetry is the mean over the tick of the averages: all of the tick's read-out
// goes in, not the two periods the averages span.  1 nm at 0.1 um: rms theta error a tick
// 0.15 -> 0.08 deg (sqrt(110 / 30) of the windows' noise gains).  Its delay is n + (K-1)/2
// inner samples, and the compensated theta still follows the truth without noise.
TEST(FrontEndBoard, TickMeanCutsTheTelemetryNoise) {
  double rms[2] = {0, 0};
  for (bool mean : {false, true}) {
    FrontEndBoardConfig c = device(0, 0, 1e-7, 20);
    c.rotation = RotationProfile::constant(deg2rad(1000));
    c.noise_m = 1e-9;
    c.demod.tick_mean = mean;
    FrontEndBoard b(c);
    ASSERT_TRUE(b.set_mode(Mode::Hold));
    rms[mean] = theta_errors(b, 400).rms_deg;
    const double n = std::floor(200e3 / c.device.natural_frequency_Hz());
    EXPECT_DOUBLE_EQ(b.telemetry_delay_s(), (n + (mean ? 49.5 : 0.0)) / 200e3);
  }
  std::printf("1 nm: rms theta error a tick, last sample %.3f deg, tick mean %.3f deg\n", rms[0], rms[1]);
  EXPECT_LT(rms[1], 0.65 * rms[0]);
  FrontEndBoardConfig c = device(0, 0, 1e-7, 20);
  c.rotation = RotationProfile::constant(deg2rad(1000));
  c.noise_m = 0;
  FrontEndBoard b(c);
  ASSERT_TRUE(b.set_mode(Mode::Hold));
  EXPECT_LT(theta_errors(b, 100).max_deg, 0.005);
}

// Why two averages: one leaves the ripple of a pattern turning at 300 rad/s (at 2 omega
// +- Omega, off its null) in theta; two null it to second order.
TEST(FrontEndBoard, SingleAverageLeavesARippleUnderFastRotation) {
  double worst[3] = {0, 0, 0};
  for (int stages : {1, 2}) {
    FrontEndBoardConfig c = device(0, 0, 1e-7, 20);
    c.rotation = RotationProfile::constant(300);
    c.noise_m = 0;
    c.demod.average_stages = stages;
    c.demod.tick_mean = false;  // the averages' own ripple (the tick's mean smooths it too)
    FrontEndBoard b(c);
    ASSERT_TRUE(b.set_mode(Mode::Hold));
    worst[stages] = theta_errors(b, 100).max_deg;
  }
  std::printf("300 rad/s: theta error, one average %.3f deg, two %.1e deg\n", worst[1], worst[2]);
  EXPECT_GT(worst[1], 0.05);
  EXPECT_LT(worst[2], 1e-3);
}

// The truth: for an isotropic linear device (0 V) the pattern of the position and the
// inertial velocity is fixed in inertial space, so the true angle is theta0 - int Omega dt
// at every instant; eq. (4) on the rotating-frame velocity ripples by about Omega/omega.
TEST(FrontEndBoard, TrueAngleHasNoRipple) {
  FrontEndBoardConfig c = device(0, 0, 1e-7, 20);
  c.rotation = RotationProfile::constant(deg2rad(1000));
  FrontEndBoard b(c);
  double worst = 0, worst_rotating = 0;
  for (int i = 0; i < 60; ++i) {
    b.tick();
    const double want = deg2rad(20) + b.true_pattern_ideal_rad();
    worst = std::max(worst, std::abs(b.true_pattern_angle_rad() - want));
    worst_rotating = std::max(worst_rotating, std::abs(angle_error(orbit(b.state(), b.omega_eff_rad_s()).phi_rad, want)));
  }
  std::printf("true angle - ideal: %.1e rad; eq. (4) on the rotating-frame velocity: %.1e rad\n", worst, worst_rotating);
  EXPECT_LT(worst, 1e-9);
  EXPECT_GT(worst_rotating, 1e-4);
}

// The truth on a device with a frequency split (0.1 %, free, no rotation): eq. (4) on one
// state ripples twice a cycle, which a tick-rate reading turns into frame-to-frame noise;
// the period mean does not.  The pattern's own turn (1500 deg/s here, towards the ellipse
// of the beat) is smooth, so the third difference from tick to tick is the ripple.
TEST(FrontEndBoard, TrueAngleIsThePeriodMeanOnAMismatchedDevice) {
  FrontEndBoardConfig c = device(0.001, 30, 1e-7, 30 + 22.5);
  c.device.set_Q(1e4);
  FrontEndBoard b(c);
  std::vector<double> avg, inst;
  PatternAngleTracker unwrap;
  for (int i = 0; i < 42; ++i) {
    b.tick();
    const double phi4 = unwrap.update(b.true_orbit().phi_rad);
    if (i < 2) continue;
    avg.push_back(b.true_pattern_angle_rad());
    inst.push_back(phi4);
  }
  auto rms_third_difference = [](const std::vector<double>& v) {
    double s = 0;
    for (std::size_t k = 3; k < v.size(); ++k) s += std::pow(v[k] - 3 * v[k - 1] + 3 * v[k - 2] - v[k - 3], 2);
    return std::sqrt(s / static_cast<double>(v.size() - 3));
  };
  const double d3_avg = rms_third_difference(avg), d3_inst = rms_third_difference(inst);
  std::printf("tick-to-tick third difference: period mean %.2e deg, eq. (4) on one state %.2e deg\n",
              rad2deg(d3_avg), rad2deg(d3_inst));
  EXPECT_GT(d3_inst, 10 * d3_avg);
  // Both follow the same pattern: the mean is not an offset or a lag of its own (it refers
  // to the tick before: board.hpp).
  EXPECT_LT(std::abs(rad2deg(avg.back() - inst[inst.size() - 2])), 0.05);
}

// The truth is the period mean centred on the instant it names, not a value carried to
// it: a board ticking every inner sample (its truth at every sample, 16 behind) and one
// ticking at 2 kHz hold the same plant in Hold (the loops off, the plant does not depend
// on the tick rate), and after a 1 % step the 2 kHz board's truth for each tick's end is
// the other's at that sample.  The step makes the pattern turn at a rate that changes
// within a tick, where carrying the angle over the window's delay errs.
TEST(FrontEndBoard, TruthIsExactAtEachTicksEndAfterAStep) {
  FrontEndBoardConfig c = device(0.02, 10, 1e-7, 20);
  c.noise_m = 0;
  c.rotation = RotationProfile::constant(deg2rad(1000));
  FrontEndBoardConfig c1 = c;
  c1.loop_rate_Hz = c.inner_rate_Hz;
  FrontEndBoard a(c), b(c1);
  for (FrontEndBoard* x : {&a, &b}) {
    ASSERT_TRUE(x->set_dc_voltages(table(3, 3, 0)));
    ASSERT_TRUE(x->set_mode(Mode::Hold));
  }
  auto catch_up = [&] {  // b to the instant a's truth names
    while (b.true_pattern_time_s() < a.true_pattern_time_s() - 0.5 / c.inner_rate_Hz) b.tick();
  };
  for (int i = 0; i < 4; ++i) a.tick();
  while (b.device_time_ns() < a.device_time_ns()) b.tick();
  ASSERT_EQ(b.device_time_ns(), a.device_time_ns());
  ASSERT_TRUE(a.add_perturbation(0.01, deg2rad(30)));
  ASSERT_TRUE(b.add_perturbation(0.01, deg2rad(30)));
  double worst = 0, own0 = 0, own_turn = 0;
  for (int i = 0; i < 8; ++i) {
    a.tick();
    catch_up();
    ASSERT_EQ(b.true_pattern_time_ns(), a.true_pattern_time_ns());
    EXPECT_EQ(a.true_pattern_time_ns(), a.device_time_ns() - 500000u);  // the tick before's end
    worst = std::max(worst, std::abs(a.true_pattern_angle_rad() - b.true_pattern_angle_rad()));
    const double own = a.true_pattern_angle_rad() - a.true_pattern_ideal_rad();
    if (i == 0) own0 = own;
    own_turn = std::max(own_turn, std::abs(own - own0));
  }
  std::printf("after the step: the pattern's own turn %.3f deg in 3.5 ms; truth at 2 kHz - truth every sample: %.1e deg\n",
              rad2deg(own_turn), rad2deg(worst));
  EXPECT_GT(rad2deg(own_turn), 0.5);
  EXPECT_LT(rad2deg(worst), 1e-9);
}

// The per-sample truth history (enable_truth_history): at each tick's end it is the
// tick-end truth, in between it follows the pattern, and outside its span it is NaN.
TEST(FrontEndBoard, TruthHistoryMatchesTheTickEndsAndEndsAtItsSpan) {
  FrontEndBoardConfig c = device(0.02, 10, 1e-7, 20);
  c.noise_m = 0;
  c.rotation = RotationProfile::constant(deg2rad(1000));
  FrontEndBoard b(c);
  ASSERT_TRUE(b.set_dc_voltages(table(3, 3, 0)));
  ASSERT_TRUE(b.set_mode(Mode::Hold));
  b.enable_truth_history(400);  // 2 ms at 200 kHz
  EXPECT_TRUE(std::isnan(b.true_pattern_angle_at_rad(0.0)));  // nothing yet
  for (int i = 0; i < 3; ++i) b.tick();
  ASSERT_TRUE(b.add_perturbation(0.01, deg2rad(30)));
  double worst = 0;
  for (int i = 0; i < 6; ++i) {
    b.tick();
    worst = std::max(worst, std::abs(b.true_pattern_angle_at_rad(b.true_pattern_time_s()) - b.true_pattern_angle_rad()));
  }
  EXPECT_LT(worst, 1e-12);
  const double now = b.device_time_s(), d = static_cast<double>(b.truth_delay_samples()) / c.inner_rate_Hz;
  EXPECT_TRUE(std::isfinite(b.true_pattern_angle_at_rad(now - d)));          // the newest
  EXPECT_TRUE(std::isnan(b.true_pattern_angle_at_rad(now - d + 1e-6)));      // not yet whole
  EXPECT_TRUE(std::isfinite(b.true_pattern_angle_at_rad(now - d - 399 / c.inner_rate_Hz)));  // the oldest
  EXPECT_TRUE(std::isnan(b.true_pattern_angle_at_rad(now - d - 401 / c.inner_rate_Hz)));
  // Halfway between two samples: between their values.
  const double t_mid = now - d - 10.5 / c.inner_rate_Hz;
  const double v = b.true_pattern_angle_at_rad(t_mid), lo = b.true_pattern_angle_at_rad(t_mid - 0.5 / c.inner_rate_Hz),
               hi = b.true_pattern_angle_at_rad(t_mid + 0.5 / c.inner_rate_Hz);
  EXPECT_NEAR(v, 0.5 * (lo + hi), 1e-15);
}

// E = a^2 + q^2 and Q = 2 a q for elliptical patterns either way round, against the
// plant's orbit (no noise, 0 V: the orbit is exact).
TEST(FrontEndBoard, EnergyAndQuadratureMatchTheOrbit) {
  for (double q_rel : {0.3, -0.5}) {
    FrontEndBoardConfig c = device(0, 0);
    const double a = 1e-7, q = q_rel * a, th = deg2rad(25), w = c.device.omega_n();
    c.u0 << a * std::cos(th), a * std::sin(th), -q * w * std::sin(th), q * w * std::cos(th);
    c.noise_m = 0;
    FrontEndBoard b(c);
    ASSERT_TRUE(b.set_mode(Mode::Hold));
    Telemetry t;
    for (int i = 0; i < 20; ++i) t = b.tick();
    const Averaged v = averaged(t);
    const Orbit o = b.true_orbit();
    EXPECT_NEAR(o.b_m / o.a_m, q_rel, 1e-6);
    EXPECT_NEAR(v.E_m2 / (o.a_m * o.a_m + o.b_m * o.b_m), 1.0, 1e-5);
    EXPECT_NEAR(v.Q_m2 / (2 * o.a_m * o.b_m), 1.0, 1e-5);
    EXPECT_NEAR(angle_error(v.theta_rad(), th), 0.0, 1e-6);
    EXPECT_TRUE(t.status & kStatusPllLocked);
  }
}

// From rest, the energy loop grows the pattern to a_ref and holds it (Q = 1e4, 300 rad/s,
// 1 nm noise); it follows a new a_ref; a tight effort limit saturates it (status bit).
TEST(FrontEndBoard, EnergyLoopBuildsAndHoldsTheAmplitude) {
  FrontEndBoardConfig c = device(0, 0);
  c.device.set_Q(1e4);
  c.rotation = RotationProfile::constant(300);
  FrontEndBoard b(c);
  run_loops(b, 3, 1e-7, 200, 0);
  const Gains g = gains(b, 3, 200, 0);
  for (double a_ref : {1e-7, 0.5e-7}) {
    if (a_ref != 1e-7) {
      ASSERT_TRUE(b.set_energy_loop(a_ref, g.kpE, g.kiE));
    }
    double worst = 0, worst_E = 0;
    for (int i = 0; i < 70; ++i) {
      const Telemetry t = b.tick();
      if (i < 30) continue;  // 15 ms to settle
      worst = std::max(worst, std::abs(b.amplitude_m() / a_ref - 1));
      worst_E = std::max(worst_E, std::abs(std::sqrt(averaged(t).E_m2) / a_ref - 1));
      EXPECT_FALSE(t.status & kStatusEnergySaturated);
    }
    std::printf("a_ref %.2g m: true amplitude within %.2f %%, sqrt(E) within %.2f %%\n", a_ref, 100 * worst, 100 * worst_E);
    EXPECT_LT(worst, 0.01);
    EXPECT_LT(worst_E, 0.02);
  }
  c.u_E_limit_V = 1e-4;
  FrontEndBoard s(c);
  run_loops(s, 3, 1e-7, 200, 0);
  const Telemetry t = s.tick();
  EXPECT_TRUE(t.status & kStatusEnergySaturated);
  EXPECT_NEAR(std::abs(t.u_E_V), 1e-4, 1e-12);
}

// A 1 % mismatch at 30 deg, not trimmed, no rotation: the quadrature loop nulls Q, and its
// steady effort balances the mismatch's coupling across the pattern,
// G u_Q = -h sin 2(theta - alpha): negative for theta above alpha, positive below.
TEST(FrontEndBoard, QuadratureLoopNullsQWithOnePercentMismatch) {
  for (double theta0 : {30.0 + 22.5, 30.0 - 22.5}) {
    FrontEndBoardConfig c = device(0.01, 30, 1e-7, theta0);
    c.device.set_Q(1e4);
    FrontEndBoard b(c);
    run_loops(b, 3, 1e-7, 200, 200);
    const Gains g = gains(b, 3, 200, 200);
    double sum_q = 0, sum_uQ = 0, sum_want = 0, worst_ba = 0;
    for (int i = 0; i < 60; ++i) {
      const Telemetry t = b.tick();
      if (i < 30) continue;
      const Averaged v = averaged(t);
      sum_q += std::abs(v.Q_m2 / v.E_m2);
      sum_uQ += t.u_Q_V_per_m;
      sum_want += -c.device.h_N_per_m * std::sin(2 * (v.theta_rad() - c.device.alpha_rad)) / g.G;
      worst_ba = std::max(worst_ba, std::abs(b.true_orbit().b_m / b.true_orbit().a_m));
    }
    std::printf("theta0 %.1f deg: |Q/E| %.1e, true |b/a| <= %.1e, u_Q %.4g V/m, -h sin 2(theta-alpha)/G %.4g V/m\n",
                theta0, sum_q / 30, worst_ba, sum_uQ / 30, sum_want / 30);
    EXPECT_LT(sum_q / 30, 0.01);
    EXPECT_LT(worst_ba, 0.005);
    EXPECT_EQ(sum_uQ > 0, theta0 < 30);
    EXPECT_NEAR(sum_uQ / sum_want, 1.0, 0.1);
  }
}

// An isotropic device at Q = 1e4 under 1000 deg/s with the energy loop holding the
// amplitude: the pattern must turn with the case (angular gain 1).  Without the drive's
// lead, the energy loop's force, aimed along the pattern of one period ago, drags the
// pattern with the case: the gain is short by about theta_dot D omega / (2 Q).
TEST(FrontEndBoard, DriveLeadKeepsTheAngularGainAtOne) {
  double shortfall[2] = {0, 0};
  for (int lead = 0; lead < 2; ++lead) {
    FrontEndBoardConfig c = device(0, 0, 1e-7, 0);
    c.device.set_Q(1e4);
    c.noise_m = 0;
    c.rotation = RotationProfile::constant(deg2rad(1000));
    c.drive_lead = lead == 1;
    FrontEndBoard b(c);
    run_loops(b, 3, 1e-7, 50, 500);
    double th0 = 0, ideal0 = 0;
    for (int i = 0; i < 440; ++i) {
      b.tick();
      if (i == 40) {
        th0 = b.true_pattern_angle_rad();
        ideal0 = b.true_pattern_ideal_rad();
      }
    }
    shortfall[lead] = 1 - (b.true_pattern_angle_rad() - th0) / (b.true_pattern_ideal_rad() - ideal0);
  }
  std::printf("angular gain short of 1 over 0.2 s: %.2e without the lead, %.2e with it\n", shortfall[0], shortfall[1]);
  EXPECT_GT(shortfall[0], 2e-4);
  EXPECT_LT(std::abs(shortfall[1]), 0.25 * shortfall[0]);
}

// Trimmed to h/kn = 1e-3 at 30 deg, under 300 rad/s: with the quadrature loop (500 Hz) the
// ellipticity stays within about 1 % as the pattern turns, the PLL stays locked, the amplitude is
// held, and the pattern precesses with gain 1 within 0.2 %.  Without it, the mismatch
// makes the pattern elliptical (the loop is what holds Q at zero).
TEST(FrontEndBoard, QuadratureLoopHoldsQUnderRotation) {
  for (double bwQ : {500.0, 0.0}) {
    FrontEndBoardConfig c = device(0.001, 30);
    c.device.set_Q(1e4);
    c.rotation = RotationProfile::constant(300);
    FrontEndBoard b(c);
    run_loops(b, 3, 1e-7, 200, bwQ);
    double worst_ba = 0, worst_a = 0, th0 = 0, ideal0 = 0;
    bool always_locked = true;
    for (int i = 0; i < 240; ++i) {
      const Telemetry t = b.tick();
      if (i == 40) {
        th0 = b.true_pattern_angle_rad();
        ideal0 = b.true_pattern_ideal_rad();
      }
      if (i <= 40) continue;
      worst_ba = std::max(worst_ba, std::abs(b.true_orbit().b_m / b.true_orbit().a_m));
      worst_a = std::max(worst_a, std::abs(b.amplitude_m() / 1e-7 - 1));
      always_locked = always_locked && (t.status & kStatusPllLocked);
    }
    const double gain = (b.true_pattern_angle_rad() - th0) / (b.true_pattern_ideal_rad() - ideal0);
    std::printf("quadrature loop %.0f Hz: |b/a| <= %.4f, amplitude within %.2f %%, gain %.5f over 100 ms\n", bwQ,
                worst_ba, 100 * worst_a, gain);
    if (bwQ > 0) {
      EXPECT_LT(worst_ba, 0.015);  // 0.0098 seen
      EXPECT_TRUE(always_locked);
      EXPECT_LT(worst_a, 0.02);
      EXPECT_NEAR(gain, 1.0, 0.002);
    } else {
      EXPECT_GT(worst_ba, 0.02);
    }
  }
}

namespace {
// Static deflection by x1 and x2 at V (0 V elsewhere): kn x0 = eps0 t g V^2 / (d - x0)^2,
// the sample mode's nominal model of the deflection (rt/runner/src/calibrate.cpp).
double holding_V(const DeviceParams& p, double x0) {
  const auto& el = p.el;
  return std::sqrt(p.kn_N_per_m * x0 * (el.d_m - x0) * (el.d_m - x0) / (el.eps0_F_per_m * el.t_m * el.g_m));
}
}  // namespace

// The paper's device (h/kn = 10 % at 10 deg, Q = 1e4) under 300 rad/s at 0 V, as in the
// sample mode: settle 0.5 ms, ramp 3 ms, hold 0.5 ms, record 20 ms at 200 kHz.  The
// record identifies h and alpha as the sample mode does (tests/runner/test_runner: within
// 0.05 % and 0.05 deg).
// The read-out chain on the board: the capture's zeroing over the settle (the device at
// rest) takes the offsets out and reports them in the header; the record is then the
// same motion through the pick-off, x and g (y cos s + x sin s).
TEST(FrontEndBoard, ReadoutChainShowsInTheCaptureRecord) {
  std::vector<float> rec[2];
  RecordHeader hdr[2];
  const ReadoutChain chain{3e-9, -2e-9, 1.1, deg2rad(5)};
  for (int k = 0; k < 2; ++k) {
    FrontEndBoardConfig c = device(0.01, 30);
    c.device.set_Q(1e4);
    c.noise_m = 0;
    if (k == 1) c.readout = chain;
    FrontEndBoard b(c);
    ASSERT_TRUE(b.set_mode(Mode::Hold));
    ASSERT_TRUE(b.set_capture_timing(0.5e-3, 3e-3, 0.5e-3));
    ASSERT_TRUE(b.start_capture(3, holding_V(c.device, 1e-7), deg2rad(20), 5e-3));
    for (int i = 0; i < 100 && !b.record_ready(); ++i) b.tick();
    ASSERT_TRUE(b.record_ready());
    rec[k] = b.record_xy();
    hdr[k] = b.record_header();
  }
  EXPECT_NEAR(hdr[1].zero_x_m - hdr[0].zero_x_m, 3e-9, 1e-13);
  EXPECT_NEAR(hdr[1].zero_y_m - hdr[0].zero_y_m, -2e-9, 1e-13);
  ASSERT_EQ(rec[0].size(), rec[1].size());
  double worst = 0;
  for (std::size_t k = 0; k + 1 < rec[0].size(); k += 2) {
    const double x = rec[0][k], y = rec[0][k + 1];
    const double want_y = 1.1 * (y * std::cos(deg2rad(5)) + x * std::sin(deg2rad(5)));
    worst = std::max({worst, std::abs(rec[1][k] - x), std::abs(rec[1][k + 1] - want_y)});
  }
  EXPECT_LT(worst, 5e-13);  // the capacitances' quantum (1e-6 fF): 0.15 pm here
}

TEST(FrontEndBoard, CaptureRecordIdentifiesTheDevice) {
  FrontEndBoardConfig c = device(0.10, 10);
  c.device.set_Q(1e4);
  c.rotation = RotationProfile::constant(300);
  FrontEndBoard b(c);
  ASSERT_TRUE(b.set_mode(Mode::Hold));
  ASSERT_TRUE(b.set_capture_timing(0.5e-3, 3e-3, 0.5e-3));
  ASSERT_TRUE(b.start_capture(3, holding_V(c.device, 1e-7), 0.0, 20e-3));
  std::vector<int> phases;
  double x_hold = 0;
  Telemetry t;
  for (int i = 0; i < 100 && !b.record_ready(); ++i) {
    t = b.tick();
    EXPECT_EQ(t.mode, Mode::Capture);
    if (phases.empty() || phases.back() != static_cast<int>(t.capture_phase)) phases.push_back(static_cast<int>(t.capture_phase));
    if (t.capture_phase == CapturePhase::Hold) x_hold = b.state()[0];
  }
  ASSERT_TRUE(b.record_ready());
  EXPECT_EQ(phases, (std::vector<int>{2, 3, 4, 5}));  // settle ends within the first tick
  EXPECT_NEAR(x_hold, 1e-7, 0.1e-7);                   // held near the nominal deflection
  EXPECT_TRUE(t.status & kStatusRecordReady);
  EXPECT_EQ(t.record_id, 3);
  const RecordHeader& h = b.record_header();
  EXPECT_EQ(h.n_samples, 4000u);
  EXPECT_EQ(h.fs_Hz, 200e3);
  EXPECT_EQ(h.release_ns, 4000000u);
  EXPECT_LT(std::abs(h.zero_x_m), 1e-9);
  Record r;
  r.fs_Hz = h.fs_Hz;
  for (std::size_t k = 0; k < h.n_samples; ++k) {
    r.x_m.push_back(b.record_xy()[2 * k]);
    r.y_m.push_back(b.record_xy()[2 * k + 1]);
  }
  PreciseOptions opt;
  opt.estimate_rate = true;  // as the runner does
  const Identified id = identify_precise(r, c.device.m_kg, c.device.kn_N_per_m, opt);
  const Identified paper = identify_paper(r, c.device.m_kg);
  std::printf("identified from the front end's record: precise h/kn %.4f %% alpha %.4f deg (rate %.1f rad/s); "
              "paper h/kn %.3f %% alpha %.3f deg\n",
              100 * id.h_rel(), rad2deg(id.alpha_rad), id.omega_rad_per_s, 100 * paper.h_rel(), rad2deg(paper.alpha_rad));
  EXPECT_NEAR(100 * id.h_rel(), 10.0, 0.05);
  EXPECT_NEAR(rad2deg(id.alpha_rad), 10.0, 0.05);
  // The transfer is done: Hold, loops off, the data kept for re-sends.
  b.record_consumed();
  t = b.tick();
  EXPECT_EQ(t.mode, Mode::Hold);
  EXPECT_EQ(t.capture_phase, CapturePhase::Idle);
  EXPECT_FALSE(t.status & kStatusRecordReady);
  EXPECT_EQ(b.record_xy().size(), 8000u);
  ASSERT_TRUE(b.set_mode(Mode::Run));
  EXPECT_EQ(b.tick().u_E_V, 0.0);  // the capture turned the energy loop off
}

// The deflection goes to the pair that pulls towards the axis, over the DC voltages: at
// 135 deg x3, x4 and y1, y2, by v sqrt(r |cos|) and v sqrt(r |sin|) (half-way up the ramp
// and at full v).  With or without a bias it pulls the mass towards the axis.
TEST(FrontEndBoard, CaptureDeflectsTowardsTheAxis) {
  for (double bias : {1.0, 0.0}) {
    FrontEndBoard b(device(0, 0));
    ASSERT_TRUE(b.set_dc_voltages(table(bias, bias, 0)));
    ASSERT_TRUE(b.set_capture_timing(0.5e-3, 1e-3, 5e-3));
    ASSERT_TRUE(b.start_capture(9, 4.0, deg2rad(135), 1e-3));
    b.tick();
    b.tick();  // settled, then half the ramp
    ASSERT_EQ(b.capture_phase(), CapturePhase::Ramp);
    const double vh = 4.0 * std::sqrt((101.0 / 200.0) * std::sqrt(0.5));  // the 101st of 200 ramp intervals
    EXPECT_NEAR(b.applied_voltages().Vx[2], bias + vh, 1e-12);
    b.tick();
    b.tick();
    ASSERT_EQ(b.capture_phase(), CapturePhase::Hold);
    const ElectrodeVoltages& V = b.applied_voltages();
    const double v = 4.0 * std::sqrt(std::sqrt(0.5));
    EXPECT_DOUBLE_EQ(V.Vx[0], bias);
    EXPECT_DOUBLE_EQ(V.Vx[1], bias);
    EXPECT_NEAR(V.Vx[2], bias + v, 1e-12);
    EXPECT_NEAR(V.Vx[3], bias + v, 1e-12);
    EXPECT_NEAR(V.Vy[0], bias + v, 1e-12);
    EXPECT_NEAR(V.Vy[1], bias + v, 1e-12);
    EXPECT_DOUBLE_EQ(V.Vy[2], bias);
    EXPECT_DOUBLE_EQ(V.Vy[3], bias);
    EXPECT_GT(-b.state()[0], 1e-9);  // pulled towards -x, +y
    EXPECT_GT(b.state()[1], 1e-9);
  }
  FrontEndBoard b(device(0, 0));
  ASSERT_TRUE(b.start_capture(9, 0.8, 0, 1e-3));
  // A StartCapture during a capture restarts it.
  ASSERT_TRUE(b.start_capture(10, 4.0, 0, 1e-3));
  EXPECT_EQ(b.capture_phase(), CapturePhase::Settle);
  EXPECT_EQ(b.record_id(), 10);
}

// Hold: exactly the DC voltages.  Run: plus the feedback with signs (+, +, -, -) on each
// axis.  Safe and a tripped deadline: every electrode at 0 V (status bit 0x0004).
TEST(FrontEndBoard, VoltagesPerMode) {
  FrontEndBoard b(device(0, 0, 1e-7, 30));
  const std::array<double, 8> dc = table(3, 2.5, 0.2);
  ASSERT_TRUE(b.set_dc_voltages(dc));
  ASSERT_TRUE(b.set_mode(Mode::Hold));
  b.tick();
  for (std::size_t k = 0; k < 4; ++k) {
    EXPECT_EQ(b.applied_voltages().Vx[k], dc[k]);
    EXPECT_EQ(b.applied_voltages().Vy[k], dc[4 + k]);
  }
  const Gains g = gains(b, 3, 200, 200);
  ASSERT_TRUE(b.set_energy_loop(0.5e-7, g.kpE, g.kiE));
  ASSERT_TRUE(b.set_quad_loop(true, g.kpQ, g.kiQ));
  ASSERT_TRUE(b.set_mode(Mode::Run));
  const Telemetry t = b.tick();
  EXPECT_NE(t.u_E_V, 0.0);
  const ElectrodeVoltages& V = b.applied_voltages();
  const double vx = V.Vx[0] - dc[0], vy = V.Vy[0] - dc[4];
  EXPECT_GT(std::abs(vx), 1e-6);
  const std::array<double, 4> sign{1, 1, -1, -1};
  for (std::size_t k = 0; k < 4; ++k) {
    EXPECT_NEAR(V.Vx[k] - dc[k], sign[k] * vx, 1e-12);
    EXPECT_NEAR(V.Vy[k] - dc[4 + k], sign[k] * vy, 1e-12);
  }
  b.set_deadline_tripped(true);
  Telemetry d = b.tick();
  EXPECT_TRUE(d.status & kStatusDeadline);
  for (double v : b.applied_voltages().Vx) EXPECT_EQ(v, 0.0);
  for (double v : b.applied_voltages().Vy) EXPECT_EQ(v, 0.0);
  b.set_deadline_tripped(false);
  d = b.tick();
  EXPECT_FALSE(d.status & kStatusDeadline);
  EXPECT_NE(b.applied_voltages().Vx[0], 0.0);
  ASSERT_TRUE(b.set_mode(Mode::Safe));
  d = b.tick();
  EXPECT_EQ(d.mode, Mode::Safe);
  EXPECT_EQ(d.u_E_V, 0.0);
  for (double v : b.applied_voltages().Vx) EXPECT_EQ(v, 0.0);
  for (double v : b.applied_voltages().Vy) EXPECT_EQ(v, 0.0);
}

// Every refused setting changes nothing and shows kStatusRefused in the next telemetry
// only.  Gains of 0 are allowed.
TEST(FrontEndBoard, RefusedSettingsAreFlaggedForOneTick) {
  FrontEndBoard b(device(0, 0, 1e-7));
  ASSERT_TRUE(b.set_dc_voltages(table(3, 3, 0)));
  ASSERT_TRUE(b.set_mode(Mode::Hold));
  EXPECT_FALSE(b.tick().status & kStatusRefused);
  const double nan = std::nan("");
  const std::vector<std::function<bool()>> refused{
      [&] { return b.set_mode(Mode::Capture); },
      [&] { return b.set_mode(static_cast<Mode>(7)); },
      [&] { return b.set_energy_loop(nan, 1, 1); },
      [&] { return b.set_energy_loop(-1e-9, 1, 1); },
      [&] { return b.set_energy_loop(1.5e-6, 1, 1); },  // beyond half the gap
      [&] { return b.set_energy_loop(1e-7, -1, 0); },
      [&] { return b.set_quad_loop(true, kInf, 0); },
      [&] { return b.set_quad_loop(true, 1, -1); },
      [&] { return b.set_pll(nan, 100); },
      [&] { return b.set_pll(9000, 0); },
      [&] { return b.set_capture_timing(-1, 0, 0); },
      [&] { return b.set_capture_timing(1e-3, nan, 0); },
      [&] { return b.start_capture(0, 1, 0, 1e-3); },
      [&] { return b.start_capture(1, 21, 0, 1e-3); },  // beyond voltage_limit_V
      [&] { return b.start_capture(1, -1, 0, 1e-3); },
      [&] { return b.start_capture(1, 1, nan, 1e-3); },
      [&] { return b.start_capture(1, 1, 0, 0); },
      [&] { return b.start_capture(1, 1, 0, 1.0); },  // beyond max_record_s
      [&] {
        auto v = table(3, 3, 0);
        v[5] = 20.5;
        return b.set_dc_voltages(v);
      },
      [&] {
        auto v = table(3, 3, 0);
        v[0] = nan;
        return b.set_dc_voltages(v);
      },
  };
  for (std::size_t i = 0; i < refused.size(); ++i) {
    EXPECT_FALSE(refused[i]()) << "case " << i;
    const Telemetry t = b.tick();
    EXPECT_TRUE(t.status & kStatusRefused) << "case " << i;
    EXPECT_EQ(t.mode, Mode::Hold) << "case " << i;
    EXPECT_FALSE(b.tick().status & kStatusRefused) << "case " << i;
    EXPECT_EQ(b.dc_voltages(), table(3, 3, 0));
  }
  EXPECT_EQ(b.stats().refused, refused.size());
  EXPECT_TRUE(b.set_energy_loop(0, 0, 0));
  EXPECT_TRUE(b.set_quad_loop(false, 0, 0));
  b.note_refused();  // a frame the adapter could not take
  EXPECT_TRUE(b.tick().status & kStatusRefused);
}

// Time, the rotation and the perturbation commands (as the sample-mode emulator's).
TEST(FrontEndBoard, TimeRotationAndPerturbation) {
  FrontEndBoardConfig c = device(0, 0, 1e-7, 10);
  c.rotation = RotationProfile::constant(100);
  FrontEndBoard b(c);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(b.tick().tick, static_cast<std::uint64_t>(i + 1));
  EXPECT_EQ(b.device_time_ns(), 1500000u);
  EXPECT_EQ(b.stats().inner_samples, 300u);
  const double before = b.ideal_angle_rad(), theta = b.true_pattern_angle_rad();
  EXPECT_NEAR(before, -0.15, 1e-12);
  EXPECT_NEAR(b.true_pattern_time_s(), 1e-3, 1e-12);  // the tick before's end (board.hpp)
  EXPECT_NEAR(b.true_pattern_ideal_rad(), -0.1, 1e-12);
  ASSERT_TRUE(b.set_rotation(RotationProfile::constant(-200)));
  EXPECT_NEAR(b.ideal_angle_rad(), before, 1e-12);
  EXPECT_EQ(b.Omega_rad_s(), -200);
  b.tick();
  b.tick();
  EXPECT_NEAR(b.ideal_angle_rad(), before + 0.2, 1e-12);
  // The truth at 2 ms: -0.05 rad at 100 rad/s to 1.5 ms, then +0.1 at -200 rad/s.
  EXPECT_NEAR(b.true_pattern_ideal_rad(), -0.1 - 0.05 + 0.1, 1e-12);
  EXPECT_NEAR(b.true_pattern_angle_rad(), theta + 0.05, 1e-6);  // inertial velocity kept
  EXPECT_TRUE(b.add_perturbation(0.01, deg2rad(30)));
  EXPECT_NEAR(b.plant().params().perturb_h_N_per_m, 0.01 * c.device.kn_N_per_m, 1e-15);
  EXPECT_FALSE(b.add_perturbation(1.5, 0));
  EXPECT_NEAR(b.plant().params().perturb_h_N_per_m, 0.01 * c.device.kn_N_per_m, 1e-15);
}

// A deflection far beyond the gap's stability pulls the mass in: held at the stop,
// status bit 0x0008.
TEST(FrontEndBoard, PullInIsHeldAtTheStop) {
  FrontEndBoard b(device(0, 0));
  ASSERT_TRUE(b.set_dc_voltages(table(3, 3, 0)));
  ASSERT_TRUE(b.set_capture_timing(0.5e-3, 0.5e-3, 1e-3));
  ASSERT_TRUE(b.start_capture(1, 20, 0, 1e-3));
  bool pulled_in = false;
  for (int i = 0; i < 4; ++i) pulled_in = pulled_in || (b.tick().status & kStatusPullIn);
  EXPECT_TRUE(pulled_in);
  EXPECT_EQ(b.stats().pull_ins, 1u);
  EXPECT_LT(std::abs(b.state()[0]), b.config().device.el.d_m);
}

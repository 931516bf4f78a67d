// calibration/ discrepancy analysis: the fit model against the emulator's plant, and hidden effects in records made by the emulator
// (in process, through its codec and front end) with parameters drawn from seeded
// random ranges: the analysis must name each effect, recover its parameters, say
// `none` where there is none, and predict held-out data at least twice as well.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <sstream>

#include "gyro/discrepancy/discrepancy.hpp"
#include "gyro/emulator/free_run.hpp"
#include "gyro/model/integrator.hpp"

using namespace gyro;

namespace {

// ------------------------------------------------------------ the fit model -------
// The fit's model integrates the equations; the emulator's plant (RKF78 with
// error control) is the reference.  Every extension on, with rotation and a drive.
TEST(DiscrepancyModel, MatchesThePlantWithEveryExtension) {
  DeviceParams dev = paper_device(0.02, 20);
  dev.tau1_s = 0.02;
  dev.tau2_s = 0.05;
  dev.theta_tau_rad = deg2rad(35);
  dev.k3_N_per_m3 = 2e10;
  dev.dkn_per_s = 0.01;
  dev.mu_per_m2 = 5e13;
  const double W = 200;
  const Plant plant(dev, RotationProfile::constant(W));
  Integrator integ;
  MeasuredRecord r;
  r.source = "plant";
  State u(1e-7, 0, 0, 2e-3);
  const double fs = 200e3;
  const int N = 4000;
  ElectrodeVoltages V{};
  for (int k = 0; k < N; ++k) {
    const double t = k / fs;
    r.t_s.push_back(t);
    r.x_m.push_back(u[0]);
    r.y_m.push_back(u[1]);
    r.omega_rad_per_s.push_back(W);
    V = ElectrodeVoltages{};
    if (k > 1000 && k < 1500) V.Vx = {3, 3, 0, 0};  // a pull on x for 2.5 ms
    r.V.push_back(V);
    PlantInput in;
    in.V = V;
    ASSERT_EQ(integ.advance(plant, u, t, 1 / fs, in), StepStatus::Ok);
  }
  ModelParams p;
  p.kn_N_per_m = dev.kn_N_per_m;
  p.h_N_per_m = dev.h_N_per_m;
  p.alpha_rad = dev.alpha_rad;
  p.tau1_s = dev.tau1_s;
  p.tau2_s = dev.tau2_s;
  p.theta_tau_rad = dev.theta_tau_rad;
  p.k3_N_per_m3 = dev.k3_N_per_m3;
  p.dkn_per_s = dev.dkn_per_s;
  p.mu_per_m2 = dev.mu_per_m2;
  p.u0 = State(1e-7, 0, 0, 2e-3);
  NominalDevice nd{dev.m_kg, dev.kn_N_per_m, dev.el};
  std::vector<double> x, y;
  ASSERT_TRUE(simulate_model(r, nd, p, r.size(), x, y));
  double worst = 0;
  for (int k = 0; k < N; ++k) worst = std::max(worst, std::hypot(x[k] - r.x_m[k], y[k] - r.y_m[k]));
  EXPECT_LT(worst, 1e-13) << "fit model and plant disagree";  // 1e-6 of the amplitude
  // ... and it is not trivially so: without the drive the trajectories part.
  MeasuredRecord undriven = r;
  undriven.V.clear();
  ASSERT_TRUE(simulate_model(undriven, nd, p, r.size(), x, y));
  worst = 0;
  for (int k = 0; k < N; ++k) worst = std::max(worst, std::hypot(x[k] - r.x_m[k], y[k] - r.y_m[k]));
  EXPECT_GT(worst, 1e-9);
}

// ------------------------------------------------------ hidden effects ----------
// A record of the emulator with effects drawn from seeded ranges: 100 ms at 200 kHz,
// released from 0.1 um, 0.2-0.7 nm read-out noise, h/kn 0.3-3 % at 5-40 deg, Q per case.
// What the record shows beyond the effects:
enum class Scene {
  Plain,      // a free ring-down, no rotation
  Rotating,   // a constant rate of 100-300 rad/s, h/kn 0.05-0.5 % (a trimmed device: an
              // untrimmed 3 % split at these rates locks the pattern to a stiffness axis)
  Static,     // released along a stiffness axis, no rotation: one mode, the axis stays put
  Parasitic,  // plus a decaying parasitic mode outside the library (see draw)
};
struct HiddenCase {
  std::string name;
  std::vector<Extension> effects;
  std::uint64_t seed;
  double Q_lo, Q_hi;  // where the effect shows: decay-borne effects need a ring-down that decays
  double strength = 1;  // scales the effects' ranges below
  Scene scene = Scene::Plain;
  std::vector<Extension> hidden_only = {};  // hidden, but not for the record to tell (Static)
};

constexpr double kRecordSeconds = 0.1;

void PrintTo(const HiddenCase& c, std::ostream* os) { *os << c.name; }

struct Drawn {
  emu::EmulatorConfig cfg;
  MeasuredRecord rec;
  double parasitic_Hz = 0;
};

double uni(std::mt19937_64& g, double a, double b) { return std::uniform_real_distribution<double>(a, b)(g); }

Drawn draw(const HiddenCase& c) {
  std::mt19937_64 g(c.seed);
  Drawn d;
  auto& dev = d.cfg.model.device;
  const bool rotating = c.scene == Scene::Rotating;
  dev = paper_device(rotating ? uni(g, 0.0005, 0.005) : uni(g, 0.003, 0.03), uni(g, 5, 40));
  if (c.scene == Scene::Static) dev.alpha_rad = 0;  // released along x, a stiffness axis
  const double Q = uni(g, c.Q_lo, c.Q_hi);
  dev.set_Q(Q);
  const double A = 0.1e-6;
  d.cfg.emulator.x0_m = A;
  d.cfg.emulator.noise_m = uni(g, 0.2e-9, 0.7e-9);
  d.cfg.emulator.seed = g();
  d.cfg.emulator.control_rate_Hz = 200e3;
  std::vector<Extension> all = c.effects;
  all.insert(all.end(), c.hidden_only.begin(), c.hidden_only.end());
  const auto sign = [&] { return g() % 2 ? 1.0 : -1.0; };
  auto& ro = d.cfg.emulator;
  for (Extension e : all) {
    switch (e) {
      case Extension::Anisodamping: {
        const double lbar = dev.omega_n() / Q, r = std::min(0.9, c.strength * uni(g, 0.4, 0.8));
        dev.tau1_s = 2 / (lbar * (1 + r));
        dev.tau2_s = 2 / (lbar * (1 - r));
        // Damping axes within 20 deg of the stiffness axes (or of the other one): the
        // modes then decay at rates differing by rho cos 2(alpha - theta); near 45 deg the
        // mismatch only couples the split modes and all but vanishes from the record.
        dev.theta_tau_rad = dev.alpha_rad + deg2rad(uni(g, -20, 20) + (g() % 2 ? 90 : 0));
        break;
      }
      case Extension::CubicStiffness:  // (3/8) k3 A^2 / kn: 3e-4 .. 1e-3 frequency shift at release
        dev.k3_N_per_m3 = c.strength * uni(g, 3e-4, 1e-3) * dev.kn_N_per_m * 8 / (3 * A * A);
        break;
      case Extension::StiffnessDrift:
        dev.dkn_per_s = c.strength * uni(g, 5e-3, 2e-2) * (g() % 2 ? 1 : -1);
        break;
      case Extension::NonlinearDamping:
        dev.mu_per_m2 = c.strength * uni(g, 2.0, 4.0) / (A * A);
        break;
      case Extension::ReadoutOffset:
        // From about the noise (a board trims its C/V offset to that) to 5 % of the amplitude.
        ro.readout_offset_x_m = sign() * uni(g, 0.5e-9, 5e-9);
        ro.readout_offset_y_m = sign() * uni(g, 0.5e-9, 5e-9);
        break;
      case Extension::PickoffMismatch:
        // Gain 2-10 % off (electrode gap and C/V gain tolerances), axis 0.5-3 deg
        // (lithographic alignment of the pick-off electrodes).
        ro.pickoff_gain_y = 1 + sign() * uni(g, 0.02, 0.10);
        ro.pickoff_skew_deg = sign() * uni(g, 0.5, 3.0);
        break;
    }
  }
  if (rotating) d.cfg.model.rotation = RotationProfile::constant(uni(g, 100, 300));
  const auto run = emu::run_free_vibration(d.cfg, kRecordSeconds);
  d.rec.source = c.name;
  d.rec.t_s = run.t_s;
  d.rec.x_m = run.x_m;
  d.rec.y_m = run.y_m;
  if (rotating) d.rec.omega_rad_per_s = run.omega_rad_per_s;
  if (c.scene == Scene::Parasitic) {
    // A parasitic mode coupling into the pick-offs (a rocking or out-of-plane mode at
    // 1.3-1.7 f_n, 2-5 nm, decaying in 20-50 ms): no library effect makes a line there.
    d.parasitic_Hz = dev.omega_n() / (2 * kPi) * uni(g, 1.3, 1.7);
    const double a = uni(g, 2e-9, 5e-9), tau = uni(g, 0.02, 0.05), ph = uni(g, 0, 2 * kPi), ky = uni(g, 0.3, 1);
    for (std::size_t k = 0; k < d.rec.size(); ++k) {
      const double t = d.rec.t_s[k], e = a * std::exp(-t / tau), w = 2 * kPi * d.parasitic_Hz * t + ph;
      d.rec.x_m[k] += e * std::cos(w);
      d.rec.y_m[k] += ky * e * std::sin(w);
    }
  }
  return d;
}

double angle_diff_mod_pi(double a, double b) {
  double d = std::fmod(a - b, kPi);
  if (d > kPi / 2) d -= kPi;
  if (d < -kPi / 2) d += kPi;
  return d;
}

class HiddenEffect : public ::testing::TestWithParam<HiddenCase> {};

TEST_P(HiddenEffect, IsNamedAndRecovered) {
  const HiddenCase& c = GetParam();
  const Drawn d = draw(c);
  const auto& dev = d.cfg.model.device;
  NominalDevice nd{dev.m_kg, 1.55, dev.el};
  const Analysis an = analyze_discrepancy(d.rec, nd);
  for (const auto& l : an.log) std::printf("    %s\n", l.c_str());
  ExtensionSet want{};
  for (Extension e : c.effects) want = want.with(e);
  EXPECT_EQ(an.causes.str(), want.str());
  const ModelParams& p = an.extended_full.p;
  std::printf("    gain %.2f; kn %.6g (true %.6g), h/kn %.5f (%.5f), alpha %.3f (%.3f) deg, Q %.1f (%.1f)\n", an.gain,
              p.kn_N_per_m, dev.kn_N_per_m, p.h_N_per_m / p.kn_N_per_m, dev.h_N_per_m / dev.kn_N_per_m,
              rad2deg(p.alpha_rad), rad2deg(dev.alpha_rad), p.Q(dev.m_kg), dev.Q());
  // A mechanical effect grows with the record, and the paper's model must predict it at
  // least twice as badly.  A read-out effect of a few per cent stays of the noise's size
  // (the rms gain is then bounded by sqrt(1 + (effect / noise)^2)): the held-out part must
  // be explained to the noise instead.
  bool mechanical = false;
  for (Extension e : c.effects) mechanical = mechanical || !is_readout(e);
  if (mechanical) {
    EXPECT_GE(an.gain, 2.0);
  } else if (!want.empty()) {
    EXPECT_GE(an.gain, 1.2);
    EXPECT_LT(an.chosen.rms_holdout_m, 1.05 * an.unexplained.noise_m);
  }
  if (want.has(Extension::Anisodamping)) {
    // Canonical order of the truth: tau1 <= tau2.
    double t1 = dev.tau1_s, t2 = dev.tau2_s, th = dev.theta_tau_rad;
    if (t1 > t2) { std::swap(t1, t2); th += kPi / 2; }
    std::printf("    tau1 %.5g (%.5g), tau2 %.5g (%.5g), theta %.2f (%.2f) deg\n", p.tau1_s, t1, p.tau2_s, t2,
                rad2deg(p.theta_tau_rad), rad2deg(th));
    EXPECT_NEAR(p.tau1_s / t1, 1, 0.05);
    EXPECT_NEAR(p.tau2_s / t2, 1, 0.05);
    EXPECT_LT(std::abs(rad2deg(angle_diff_mod_pi(p.theta_tau_rad, th))), 5.0);
  }
  if (want.has(Extension::CubicStiffness)) {
    std::printf("    k3 %.5g (%.5g)\n", p.k3_N_per_m3, dev.k3_N_per_m3);
    EXPECT_NEAR(p.k3_N_per_m3 / dev.k3_N_per_m3, 1, 0.10);
  }
  if (want.has(Extension::StiffnessDrift)) {
    std::printf("    dkn %.5g (%.5g)\n", p.dkn_per_s, dev.dkn_per_s);
    EXPECT_NEAR(p.dkn_per_s / dev.dkn_per_s, 1, 0.10);
  }
  if (want.has(Extension::NonlinearDamping)) {
    std::printf("    mu %.5g (%.5g)\n", p.mu_per_m2, dev.mu_per_m2);
    EXPECT_NEAR(p.mu_per_m2 / dev.mu_per_m2, 1, 0.15);
  }
  const auto& ro = d.cfg.emulator;
  if (want.has(Extension::ReadoutOffset)) {
    std::printf("    offset x %.4f (%.4f) nm, y %.4f (%.4f) nm\n", 1e9 * p.offset_x_m, 1e9 * ro.readout_offset_x_m,
                1e9 * p.offset_y_m, 1e9 * ro.readout_offset_y_m);
    EXPECT_NEAR(p.offset_x_m, ro.readout_offset_x_m, 0.03 * std::abs(ro.readout_offset_x_m) + 0.02e-9);
    EXPECT_NEAR(p.offset_y_m, ro.readout_offset_y_m, 0.03 * std::abs(ro.readout_offset_y_m) + 0.02e-9);
  }
  const Observability* pickoff = nullptr;
  for (const auto& o : an.observability)
    if (o.effect == Extension::PickoffMismatch) pickoff = &o;
  ASSERT_NE(pickoff, nullptr);
  std::printf("    pickoff_mismatch: %s\n", pickoff->why.c_str());
  if (want.has(Extension::PickoffMismatch)) {
    std::printf("    gain_y %.5f (%.5f), skew %.4f (%.4f) deg\n", p.gain_y, ro.pickoff_gain_y, rad2deg(p.skew_rad),
                ro.pickoff_skew_deg);
    EXPECT_NEAR(p.gain_y, ro.pickoff_gain_y, 0.003);
    EXPECT_NEAR(rad2deg(p.skew_rad), ro.pickoff_skew_deg, 0.1);
    EXPECT_TRUE(pickoff->observable);
  }
  if (c.scene == Scene::Static) {
    EXPECT_FALSE(pickoff->observable) << "the pattern stays put: it cannot tell";
  }
  // One mode only (kn and h not determined separately) where, and only where, the device
  // is released along a stiffness axis.
  bool one_mode = false;
  for (const auto& cv : an.caveats) {
    std::printf("    the record cannot tell: %s\n", cv.c_str());
    one_mode = one_mode || cv.rfind("one mode only", 0) == 0;
  }
  EXPECT_EQ(one_mode, c.scene == Scene::Static);
  // Nothing a cause would explain is left over, and only the parasitic mode is unexplained.
  const Unexplained& u = an.unexplained;
  std::printf("    unexplained: %s\n", u.note.c_str());
  for (const auto& rj : an.rejected) std::printf("    rejected %s: %s\n", rj.ext.str().c_str(), rj.reason.c_str());
  if (c.scene == Scene::Parasitic) {
    EXPECT_TRUE(u.significant);
    ASSERT_FALSE(u.lines.empty());
    double nearest = kInf;
    for (const auto& l : u.lines) nearest = std::min(nearest, std::abs(l.frequency_Hz - d.parasitic_Hz));
    EXPECT_LT(nearest, 5.0) << "the parasitic mode at " << d.parasitic_Hz << " Hz is not among the lines";
  } else {
    EXPECT_FALSE(u.significant);
  }
  for (const auto& cand : an.candidates) {
    if (cand.ext == an.causes) {
      EXPECT_TRUE(cand.train.physical) << cand.train.bound;
    }
  }
}

std::vector<HiddenCase> hidden_cases() {
  using E = Extension;
  std::vector<HiddenCase> v;
  const auto three = [&](const std::string& name, std::vector<E> e, std::uint64_t s0, double lo, double hi) {
    for (std::uint64_t s = s0; s < s0 + 3; ++s) v.push_back({name + "_" + std::to_string(s), e, s, lo, hi});
  };
  three("none", {}, 11, 1000, 1e5);
  three("anisodamping", {E::Anisodamping}, 21, 2000, 5000);
  three("cubic", {E::CubicStiffness}, 31, 1500, 4000);
  three("drift", {E::StiffnessDrift}, 41, 2000, 5000);
  three("nldamping", {E::NonlinearDamping}, 51, 2000, 5000);
  v.push_back({"aniso_cubic_61", {E::Anisodamping, E::CubicStiffness}, 61, 800, 1500});
  v.push_back({"drift_nldamping_62", {E::StiffnessDrift, E::NonlinearDamping}, 62, 800, 1500});
  v.push_back({"cubic_drift_63", {E::CubicStiffness, E::StiffnessDrift}, 63, 700, 1200, 2});
  // The read-out chain.
  three("offset", {E::ReadoutOffset}, 71, 1000, 1e5);
  for (std::uint64_t s = 81; s < 84; ++s)
    v.push_back({"pickoff_rotating_" + std::to_string(s), {E::PickoffMismatch}, s, 2000, 2e4, 1, Scene::Rotating});
  v.push_back({"pickoff_static_91", {}, 91, 2000, 2e4, 1, Scene::Static, {E::PickoffMismatch}});
  v.push_back({"none_rotating_92", {}, 92, 1000, 1e5, 1, Scene::Rotating});
  v.push_back({"unexplained_parasitic_93", {}, 93, 2000, 2e4, 1, Scene::Parasitic});
  return v;
}

// A pick-off gain on a rotating device makes the amplitude vary with the pattern angle,
// which the nearest mechanical effect, anisodamping, fits with a negative time constant:
// that fit is flagged, listed as rejected, and never named.
TEST(PhysicalBounds, ANegativeTimeConstantIsRejectedNotNamed) {
  const Drawn d = draw({"bounds", {Extension::PickoffMismatch}, 83, 2000, 2e4, 1, Scene::Rotating});
  const auto& dev = d.cfg.model.device;
  NominalDevice nd{dev.m_kg, 1.55, dev.el};
  const ModelParams p0 = initial_guess(d.rec, nd);
  const FitResult aniso = fit_model(d.rec, nd, ExtensionSet{}.with(Extension::Anisodamping), p0, d.rec.size() / 2);
  std::printf("    anisodamping alone: tau1 %.4g s, tau2 %.4g s: %s\n", aniso.p.tau1_s, aniso.p.tau2_s, aniso.bound.c_str());
  ASSERT_TRUE(aniso.ok);
  EXPECT_FALSE(aniso.physical);
  EXPECT_LT(std::min(aniso.p.tau1_s, aniso.p.tau2_s), 0);
  EXPECT_NE(aniso.bound.find("negative time constant"), std::string::npos) << aniso.bound;
  const Analysis an = analyze_discrepancy(d.rec, nd);
  EXPECT_EQ(an.causes.str(), "pickoff_mismatch");
  bool listed = false;
  for (const auto& rj : an.rejected) listed = listed || rj.ext == ExtensionSet{}.with(Extension::Anisodamping);
  EXPECT_TRUE(listed);
  // ... and a physical fit passes the same check.
  const FitResult paper = fit_model(d.rec, nd, ExtensionSet{}, p0, d.rec.size() / 2);
  EXPECT_TRUE(paper.physical) << paper.bound;
}

INSTANTIATE_TEST_SUITE_P(Emulator, HiddenEffect, ::testing::ValuesIn(hidden_cases()),
                         [](const auto& info) { return info.param.name; });

}  // namespace

// Identification accuracy: the paper's algorithm as printed, the precise estimator, its
// efficiency against the Cramer-Rao bound, and low-Q identification.
#include <gtest/gtest.h>

#include "studies.hpp"

using namespace gyro;

namespace {
DeviceParams device(double h_rel = 0.10, double alpha_deg = 10) { return paper_device(h_rel, alpha_deg); }
const Record& paper_record() {
  static const Record r = sim::simulate_record(device(), sim::RecordSpec{});
  return r;
}
}  // namespace

TEST(Identification, PaperModeReproducesPapersFigures) {
  const DeviceParams p = device();
  const Identified id = identify_paper(paper_record(), p.m_kg);
  // The paper: (h/kn)calc = 10.23 %, alpha_calc = 10.16 deg (h over the known kn).
  EXPECT_NEAR(100 * id.h_N_per_m / p.kn_N_per_m, 10.23, 0.01);
  EXPECT_NEAR(rad2deg(id.alpha_rad), 10.16, 0.01);
}

TEST(Identification, PreciseModeNoiseFree) {
  const DeviceParams p = device();
  const Identified id = identify_precise(paper_record(), p.m_kg, p.kn_N_per_m);
  EXPECT_NEAR(100 * id.h_rel(), 10.0, 0.001);
  EXPECT_NEAR(rad2deg(id.alpha_rad), 10.0, 0.001);
  EXPECT_NEAR(id.kn_N_per_m, p.kn_N_per_m, 1e-6);
  EXPECT_GT(id.Q, 1e6);  // no damping in the record
}

TEST(Identification, PreciseIsEfficientUnderNoise) {
  const DeviceParams p = device();
  const double noise = 1e-9;
  const int runs = 40;
  double se_h = 0, se_a = 0;
  for (int i = 0; i < runs; ++i) {
    Record r = paper_record();
    sim::add_white_noise(r, noise, 100 + i);
    const Identified id = identify_precise(r, p.m_kg, p.kn_N_per_m);
    se_h += std::pow(id.h_rel() - 0.10, 2);
    se_a += std::pow(id.alpha_rad - p.alpha_rad, 2);
  }
  const Crlb cb = crlb({p.m_kg, p.kn_N_per_m, p.h_N_per_m, p.alpha_rad, kInf, State(0.1e-6, 0, 0, 0), 1e6,
                        paper_record().size(), noise, true});
  const double rh = std::sqrt(se_h / runs), ra = std::sqrt(se_a / runs);
  EXPECT_LT(rh, 1.5 * cb.h_rel);
  EXPECT_LT(ra, 1.5 * cb.alpha_rad);
  // and not implausibly better than the bound (a wrong bound would pass the above)
  EXPECT_GT(rh, 0.5 * cb.h_rel);
  EXPECT_GT(ra, 0.5 * cb.alpha_rad);
}

TEST(Identification, CrlbScalesWithNoiseAndLength) {
  const DeviceParams p = device();
  TrueRecordSpec s{p.m_kg, p.kn_N_per_m, p.h_N_per_m, p.alpha_rad, kInf, State(0.1e-6, 0, 0, 0), 1e6, 5001, 1e-9, true};
  const Crlb a = crlb(s);
  s.noise_m = 2e-9;
  EXPECT_NEAR(crlb(s).alpha_rad / a.alpha_rad, 2.0, 1e-6);
  s.noise_m = 1e-9;
  s.n_samples = 10001;
  EXPECT_LT(crlb(s).h_rel, a.h_rel / 2);  // frequency information grows as T^3
}

TEST(Identification, LowQNeedsTheEnergyController) {
  DeviceParams p = device();
  p.set_Q(50);
  const EnergyController ec{p.omega_n(), EnergyController::energy_for_amplitude(p.omega_n(), 0.1e-6),
                            20.0 * p.omega_n() / 50.0};
  sim::RecordSpec with;
  with.energy = &ec;
  Record rw = sim::simulate_record(p, with), ro = sim::simulate_record(p, sim::RecordSpec{});
  sim::add_white_noise(rw, 1e-9, 7);
  sim::add_white_noise(ro, 1e-9, 8);
  const Identified iw = identify_precise(rw, p.m_kg, p.kn_N_per_m);
  EXPECT_NEAR(100 * iw.h_rel(), 10.0, 0.05);
  EXPECT_NEAR(rad2deg(iw.alpha_rad), 10.0, 0.05);
  EXPECT_NEAR(iw.Q, 50, 1.0);
  // The energy actually was held: the controlled record ends near its start amplitude.
  EXPECT_GT(std::hypot(rw.x_m.back(), rw.y_m.back()), 0.02e-6);
  EXPECT_LT(std::hypot(ro.x_m.back(), ro.y_m.back()), 0.01e-6);
  // The paper's algorithm on the ring-down is far off in alpha.
  const Identified po = identify_paper(ro, p.m_kg);
  EXPECT_GT(std::abs(rad2deg(po.alpha_rad) - 10.0), 0.1);
}

TEST(Identification, AmbiguityFoldGivesEquivalentStiffness) {
  // (alpha, h) and (alpha - sign(alpha) pi/2, -h) are the same device (eqs. 26-27).
  const DeviceParams p = device(0.05, 60);
  const Record r = sim::simulate_record(p, sim::RecordSpec{});
  const Identified id = identify_precise(r, p.m_kg, p.kn_N_per_m);
  EXPECT_NEAR(rad2deg(id.alpha_rad), -30.0, 1e-3);
  EXPECT_NEAR(id.h_rel(), -0.05, 1e-5);
  DeviceParams q = p;
  q.h_N_per_m = id.h_N_per_m;
  q.alpha_rad = id.alpha_rad;
  EXPECT_LT((q.K() - p.K()).norm(), 1e-6);
  const Identified ip = identify_paper(r, p.m_kg);
  DeviceParams pp = p;
  pp.h_N_per_m = ip.h_N_per_m;
  pp.alpha_rad = ip.alpha_rad;
  EXPECT_LT((pp.K() - p.K()).norm() / p.h_N_per_m, 0.1);
}

TEST(Identification, TwoPeakVariantFindsTheMismatch) {
  const DeviceParams p = device(0.10, 20);
  const Identified id = identify_two_peak(sim::simulate_record(p, sim::RecordSpec{}), p.m_kg);
  EXPECT_NEAR(id.h_N_per_m / p.kn_N_per_m, 0.10, 0.015);  // 100 Hz bins
}

TEST(Identification, BadRecordsAreRejected) {
  Record r;
  r.fs_Hz = 1e6;
  r.x_m.assign(10, 0.0);
  r.y_m.assign(10, 0.0);
  EXPECT_THROW(identify_paper(r, 4.1e-10), std::invalid_argument);  // too short
  r = paper_record();
  r.x_m[5] = std::nan("");
  EXPECT_THROW(identify_precise(r, 4.1e-10, 1.55), std::invalid_argument);
  r = paper_record();
  r.y_m.pop_back();
  EXPECT_THROW(identify_precise(r, 4.1e-10, 1.55), std::invalid_argument);
  r = paper_record();
  r.fs_Hz = 0;
  EXPECT_THROW(identify_paper(r, 4.1e-10), std::invalid_argument);
}

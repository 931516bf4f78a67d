// Lot studies (tools/lot): the lot file, the draws, one device's pipeline, the rows and
// the summary.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "gyro/params/config_file.hpp"
#include "lot.hpp"

using namespace gyro;
using namespace gyro::lot;

namespace {

std::string error_of(const std::string& text) {
  try {
    parse_lot(text, "lot.toml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(LotFile, ReadsTheTablesAndKeepsTheDefaultsOfTheRest) {
  const LotSpec l = parse_lot(
      "[lot]\nname = \"a\"\nseed = 9\ndevices = 50\n[spec]\nvoltage_limit_V = 12\n"
      "[Q]\nkind = \"normal\"\nmean = 8000\nsd = 1000\n[device]\nkn_N_per_m = 1.6\n",
      "lot.toml");
  EXPECT_EQ(l.name, "a");
  EXPECT_EQ(l.seed, 9u);
  EXPECT_EQ(l.devices, 50);
  EXPECT_DOUBLE_EQ(l.spec.voltage_limit_V, 12);
  EXPECT_EQ(l.spread.Q.kind, "normal");
  EXPECT_DOUBLE_EQ(l.spread.Q.mean, 8000);
  EXPECT_EQ(l.spread.h_rel.kind, Spread{}.h_rel.kind);  // not given: the default
  EXPECT_DOUBLE_EQ(l.nominal.kn_N_per_m, 1.6);
}

TEST(LotFile, AnImpossibleDistributionIsRefusedWithFileLineAndField) {
  struct Case { const char* text; const char* want; };
  const Case cases[] = {
      {"[Q]\nkind = \"fixed\"\nvalue = -5\n", "lot.toml:3: Q.value: impossible: Q must stay in (0, inf)"},
      {"[Q]\nkind = \"uniform\"\nlo = -5\nhi = 100\n", "lot.toml:3: Q.lo: impossible"},
      {"[gap_rel]\nkind = \"fixed\"\nvalue = -1.5\n", "lot.toml:3: gap_rel.value: impossible"},
      {"[gap_rel]\nkind = \"uniform\"\nlo = -1\nhi = 0\n", "lot.toml:3: gap_rel.lo: impossible"},
      {"[h_rel]\nkind = \"normal\"\nmean = 0.9\nsd = 0.1\n", "lot.toml:4: h_rel.sd: impossible: mean +- 3 sd"},
      {"[noise_m]\nkind = \"normal\"\nmean = -1e-9\nsd = 1e-10\n", "lot.toml:3: noise_m.mean: impossible"},
      {"[alpha_deg]\nkind = \"uniform\"\nlo = 10\nhi = 5\n", "lot.toml:4: alpha_deg.hi: a uniform distribution needs lo < hi"},
      {"[alpha_deg]\nkind = \"gauss\"\n", "lot.toml:2: alpha_deg.kind"},
      {"[Q]\nkind = \"normal\"\nmean = 1000\n", "Q.sd: a normal distribution needs sd > 0"},
      {"[lot]\ndevices = 0\n", "lot.toml:2: lot.devices"},
      {"[lot]\ndevice = 10\n", "lot.toml:2: lot.device"},
      {"[spread]\nh_rel = 0.1\n", "spread"},
  };
  for (const auto& c : cases) {
    const std::string e = error_of(c.text);
    EXPECT_NE(e.find(c.want), std::string::npos) << c.text << "\n  gave: " << e;
  }
}

TEST(LotDraw, DeviceIIsAFunctionOfTheSeedAndIAlone) {
  LotSpec l;
  l.devices = 1000;
  const Drawn a = draw_device(l, 417);
  for (int i = 0; i < 5; ++i) draw_device(l, i);  // whatever ran before
  const Drawn b = draw_device(l, 417);
  EXPECT_EQ(a.h_rel, b.h_rel);
  EXPECT_EQ(a.alpha_deg, b.alpha_deg);
  EXPECT_NE(draw_device(l, 418).h_rel, a.h_rel);
  LotSpec other = l;
  other.seed = 2;
  EXPECT_NE(draw_device(other, 417).h_rel, a.h_rel);
  // The draws follow their distributions: uniform 5..15 % and a normal Q.
  l.spread.Q = Dist{"normal", 0, 0, 0, 10000, 1000};
  double hs = 0, q1 = 0, q2 = 0;
  for (int i = 0; i < 1000; ++i) {
    const Drawn d = draw_device(l, i);
    EXPECT_GE(d.h_rel, 0.05);
    EXPECT_LT(d.h_rel, 0.15);
    hs += d.h_rel;
    q1 += d.Q;
    q2 += d.Q * d.Q;
  }
  EXPECT_NEAR(hs / 1000, 0.10, 0.003);
  const double mq = q1 / 1000, sq = std::sqrt(q2 / 1000 - mq * mq);
  EXPECT_NEAR(mq, 10000, 100);
  EXPECT_NEAR(sq, 1000, 80);
  EXPECT_THROW(draw_device(l, 1000), std::invalid_argument);
}

std::string row_text(const DeviceResult& r) {
  std::ostringstream os;
  write_row(os, r);
  return os.str();
}

TEST(LotDevice, ThePapersDevicePassesAndTheRowIsTheSameEachTime) {
  LotSpec l;
  l.devices = 4;
  l.spread.h_rel = Dist{"fixed", 0.10};
  l.spread.alpha_deg = Dist{"fixed", 10.0};
  const DeviceResult r = run_device(l, 2);
  std::printf("    %s", row_text(r).c_str());
  EXPECT_TRUE(r.pass()) << r.why;
  EXPECT_NEAR(r.id_h_rel, 0.10, 1e-4);
  EXPECT_NEAR(r.id_alpha_deg, 10.0, 0.05);
  EXPECT_NEAR(r.V_DC, 4.2, 0.05);  // the paper's bias
  EXPECT_LT(r.residual_h_rel, 0.005);
  EXPECT_LT(r.angle_error_rel, 0.005);
  EXPECT_EQ(row_text(run_device(l, 2)), row_text(r));
}

TEST(LotDevice, EachFailureHasItsReason) {
  LotSpec l;
  l.devices = 1;
  l.spread.h_rel = Dist{"fixed", 0.10};
  l.spread.alpha_deg = Dist{"fixed", 10.0};
  {
    LotSpec v = l;
    v.spec.voltage_limit_V = 3;  // the paper's trim needs about 12 V on an electrode
    const DeviceResult r = run_device(v, 0);
    EXPECT_EQ(r.reason, Reason::VoltageRange) << r.why;
    EXPECT_GT(r.v_max, 3);
  }
  {
    LotSpec g = l;
    g.spread.gap_rel = Dist{"fixed", 0.05};  // the trim, solved on the nominal gap, misses
    const DeviceResult r = run_device(g, 0);
    EXPECT_EQ(r.reason, Reason::VerificationFailed) << r.why;
    EXPECT_GT(r.residual_h_rel, 0.005);
  }
  {
    LotSpec a = l;
    a.spec.angle_error_max_rel = 1e-5;
    EXPECT_EQ(run_device(a, 0).reason, Reason::AngleError);
  }
}

TEST(LotDevice, AnUnphysicalDrawIsCountedNotDropped) {
  LotSpec l;
  l.devices = 20000;
  l.spread.Q = Dist{"normal", 0, 0, 0, 1000, 330};  // mean - 3 sd = 10 > 0: allowed
  std::int64_t i = 0;
  while (i < l.devices && draw_device(l, i).Q > 0) ++i;
  ASSERT_LT(i, l.devices) << "no draw below 0 in the lot (1.2e-3 of them should be)";
  const DeviceResult r = run_device(l, i);
  EXPECT_EQ(r.reason, Reason::Unphysical);
  EXPECT_NE(r.why.find("Q = "), std::string::npos) << r.why;
  // In a summary it is a failure of its own.
  LotSpec one = l;
  one.devices = 1;
  DeviceResult r0 = r;
  r0.index = 0;
  const Summary s = summarize(one, {r0});
  EXPECT_EQ(s.passed, 0);
  for (const auto& [reason, n] : s.by_reason) EXPECT_EQ(n, reason == Reason::Unphysical ? 1 : 0);
}

TEST(LotSummary, YieldWithItsWilsonIntervalAndEveryDeviceOnce) {
  LotSpec l;
  l.devices = 2000;
  std::vector<DeviceResult> rows(2000);
  for (int i = 0; i < 2000; ++i) {
    rows[static_cast<std::size_t>(i)].index = i;
    rows[static_cast<std::size_t>(i)].reason = i < 654 ? Reason::Pass : Reason::VerificationFailed;
  }
  const Summary s = summarize(l, rows);
  EXPECT_DOUBLE_EQ(s.yield, 0.327);
  EXPECT_NEAR(s.ci_lo, 0.306789, 2e-6);  // Wilson, z = 1.96 (computed apart, in Python)
  EXPECT_NEAR(s.ci_hi, 0.347874, 2e-6);
  rows[5].index = 6;  // 5 missing, 6 twice
  try {
    summarize(l, rows);
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("missing 5"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("more than once 6"), std::string::npos) << e.what();
  }
}

}  // namespace

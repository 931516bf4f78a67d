// What the procedures share (rt/runner: procedure.hpp/.cpp, deflect_ramp.hpp,
// record_phase.cpp): the phase clock, the electrode drive within the limit, the
// deflect-and-release timing with its hold, and the preallocated record.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "gyro/runner/deflect_ramp.hpp"
#include "gyro/runner/procedure.hpp"
#include "gyro/runner/record_phase.hpp"

using namespace gyro;

namespace {
enum class P { A, B };
}

TEST(RunnerProcedure, APhaseEnteredDuringAPeriodCountsFromTheNext) {
  PhaseClock<P> c(P::A);
  for (int i = 0; i < 3; ++i) {  // entered before the first period: 0, 1, 2
    c.begin_period();
    EXPECT_EQ(c.n(), i);
    c.end_period();
  }
  c.begin_period();
  c.enter(P::B);  // during the period
  c.end_period();
  EXPECT_EQ(c.phase(), P::B);
  c.begin_period();
  EXPECT_EQ(c.n(), 0);  // B's first period of its own
  c.end_period();
  EXPECT_EQ(c.n(), 1);
}

TEST(RunnerProcedure, PeriodsAreWholeAndAtLeastOne) {
  EXPECT_EQ(periods(3e-3, 200e3), 600);
  EXPECT_EQ(periods(0.0, 200e3), 1);
  EXPECT_EQ(periods(2.4e-6, 200e3), 1);
}

TEST(RunnerProcedure, DeflectRampRisesHoldsThenReleases) {
  const DeflectRamp r(3e-3, 200e3);
  EXPECT_DOUBLE_EQ(DeflectRamp::kHoldBeforeRelease_s, 0.2e-3);
  EXPECT_EQ(r.ramp_periods(), 600);
  EXPECT_EQ(r.release_periods(), 640);  // + 0.2 ms at 200 kHz
  EXPECT_DOUBLE_EQ(r.fraction(0), 1.0 / 600);
  EXPECT_DOUBLE_EQ(r.fraction(299), 0.5);
  EXPECT_DOUBLE_EQ(r.fraction(599), 1.0);
  EXPECT_DOUBLE_EQ(r.fraction(620), 1.0);  // held at full force
  EXPECT_FALSE(r.released(638));
  EXPECT_TRUE(r.released(639));  // the 640th period of the phase is the release
  const DeflectRamp no_hold(3e-3, 200e3, 0.0);  // a hold is at least one period
  EXPECT_EQ(no_hold.release_periods(), 601);
}

TEST(RunnerProcedure, DriveVoltagesAreClampedCountedAndFinite) {
  bus::DriveVoltages d;
  std::uint64_t clamps = 0;
  DriveVoltages v;
  v.V_DC = 4.0;
  drive_voltages(d, v, 20.0, bus::DriveMode::Excite, clamps);
  EXPECT_EQ(d.mode, bus::DriveMode::Excite);
  EXPECT_EQ(clamps, 0u);
  for (double x : d.V) EXPECT_LE(std::abs(x), 20.0);
  v.V_DC = 30.0;
  drive_voltages(d, v, 20.0, bus::DriveMode::Operate, clamps);
  EXPECT_GT(clamps, 0u);
  for (double x : d.V) EXPECT_LE(std::abs(x), 20.0);
  v.V_DC = std::numeric_limits<double>::quiet_NaN();
  drive_voltages(d, v, 20.0, bus::DriveMode::Operate, clamps);
  for (double x : d.V) EXPECT_EQ(x, 0.0);
  drive_safe(d);
  EXPECT_EQ(d.mode, bus::DriveMode::Safe);
  for (double x : d.V) EXPECT_EQ(x, 0.0);
}

TEST(RunnerProcedure, RecordPhaseFillsItsPreallocatedRecord) {
  RecordPhase r(1e-3, 200e3);  // 200 samples
  const double* before = r.record().x_m.data();
  for (int round = 0; round < 2; ++round) {
    r.start();
    EXPECT_EQ(r.record().size(), 0u);
    int n = 0;
    while (!r.add(Eigen::Vector2d(n * 1e-9, -n * 1e-9))) ++n;
    EXPECT_EQ(n + 1, 200);
    EXPECT_EQ(r.record().size(), 200u);
    EXPECT_DOUBLE_EQ(r.record().y_m.back(), -199e-9);
  }
  EXPECT_EQ(r.record().x_m.data(), before);  // never reallocated
  EXPECT_DOUBLE_EQ(r.record().fs_Hz, 200e3);
}

// rt/process (gyro_process): what gyro-rt and gyro-emulator share as processes.
#include <gtest/gtest.h>
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "gyro/process/latency_stats.hpp"
#include "gyro/process/progress.hpp"
#include "gyro/process/realtime.hpp"
#include "gyro/process/signals.hpp"
#include "gyro/process/transport.hpp"

using namespace gyro;
using namespace gyro::process;
namespace fs = std::filesystem;
using json = nlohmann::json;

// --- latency statistics ------------------------------------------------------------

TEST(EmulatorLatency, MinAvgP99Max) {
  LatencyStats l;
  EXPECT_EQ(l.percentile_us(99), 0.0);
  for (int i = 1; i <= 100; ++i) l.add(i - 0.5);
  EXPECT_DOUBLE_EQ(l.min_us(), 0.5);
  EXPECT_DOUBLE_EQ(l.max_us(), 99.5);
  EXPECT_DOUBLE_EQ(l.avg_us(), 50.0);
  EXPECT_DOUBLE_EQ(l.percentile_us(99), 99.0);  // upper edge of the 99th 1-us bin
  EXPECT_DOUBLE_EQ(l.percentile_us(50), 50.0);
  l.add(25000);  // beyond the histogram: the exact max
  EXPECT_DOUBLE_EQ(l.percentile_us(100), 25000.0);
  EXPECT_EQ(l.count(), 101u);
}

TEST(LatencyStats, PercentilesOfASkewedSet) {
  LatencyStats l;
  for (int i = 0; i < 990; ++i) l.add(3.2);   // bin [3, 4)
  for (int i = 0; i < 10; ++i) l.add(512.7);  // the 1 % tail, bin [512, 513)
  EXPECT_DOUBLE_EQ(l.percentile_us(50), 4.0);
  EXPECT_DOUBLE_EQ(l.percentile_us(99), 4.0);  // the 990th of 1000 is still in the bulk
  EXPECT_DOUBLE_EQ(l.percentile_us(99.1), 512.7);  // bin edge 513 clamped to the max
  EXPECT_DOUBLE_EQ(l.percentile_us(0), 4.0);   // the first sample's bin, its upper edge
  EXPECT_NEAR(l.avg_us(), (990 * 3.2 + 10 * 512.7) / 1000, 1e-9);
}

TEST(LatencyStats, NegativeAndNaNCountAsZeroAndResetEmpties) {
  LatencyStats l;
  l.add(-5);
  l.add(std::numeric_limits<double>::quiet_NaN());
  EXPECT_EQ(l.count(), 2u);
  EXPECT_EQ(l.min_us(), 0.0);
  EXPECT_EQ(l.max_us(), 0.0);
  EXPECT_EQ(l.percentile_us(99), 0.0);
  l.reset();
  EXPECT_EQ(l.count(), 0u);
  EXPECT_EQ(l.avg_us(), 0.0);
}

// --- deadline arithmetic -----------------------------------------------------------

TEST(Pacer, DeadlinesAdvanceByThePeriodFromTheStartNotFromTheWakeUp) {
  Pacer p(1'000'000);  // 1 ms
  p.start(5'000'000'000);
  EXPECT_EQ(p.advance(), 5'001'000'000);
  EXPECT_DOUBLE_EQ(p.woke(5'001'030'000), 30.0);  // 30 us late
  EXPECT_EQ(p.finished(5'001'500'000), Pacer::End::OnTime);
  EXPECT_EQ(p.advance(), 5'002'000'000);  // not wake + period: no drift
  EXPECT_DOUBLE_EQ(p.woke(5'001'999'000), 0.0);  // early (a coarse clock) records 0
  EXPECT_EQ(p.latency().count(), 2u);
  EXPECT_DOUBLE_EQ(p.latency().max_us(), 30.0);
  EXPECT_EQ(p.overruns(), 0u);
}

TEST(Pacer, OverrunWhenTheCycleEndsAfterTheNextDeadlineResyncWhenHopelesslyBehind) {
  Pacer p(1000, 100);  // 1 us, resync beyond 100 periods
  p.start(0);
  p.advance();                                            // deadline 1000
  EXPECT_EQ(p.finished(2000), Pacer::End::OnTime);        // exactly the next deadline
  EXPECT_EQ(p.finished(2001), Pacer::End::Overrun);
  EXPECT_EQ(p.deadline_ns(), 1000);                       // an overrun keeps the schedule
  EXPECT_EQ(p.finished(1000 + 100 * 1000), Pacer::End::Overrun);
  EXPECT_EQ(p.finished(1000 + 100 * 1000 + 1), Pacer::End::Resync);
  EXPECT_EQ(p.deadline_ns(), 101'001);                    // afresh from the cycle's end
  EXPECT_EQ(p.advance(), 102'001);
  EXPECT_EQ(p.overruns(), 3u);
  EXPECT_EQ(p.resyncs(), 1u);
}

TEST(Pacer, ANonPositivePeriodIsOneNanosecond) {
  Pacer p(0);
  EXPECT_EQ(p.period_ns(), 1);
  p.start(10);
  EXPECT_EQ(p.advance(), 11);
}

TEST(Realtime, ToTimespecSplitsSecondsAndNanoseconds) {
  const timespec a = to_timespec(3'999'999'999);
  EXPECT_EQ(a.tv_sec, 3);
  EXPECT_EQ(a.tv_nsec, 999'999'999);
  const timespec b = to_timespec(4'000'000'000);
  EXPECT_EQ(b.tv_sec, 4);
  EXPECT_EQ(b.tv_nsec, 0);
}

TEST(Realtime, SleepUntilAnAbsoluteDeadline) {
  const std::int64_t t0 = mono_ns();
  EXPECT_EQ(sleep_until_ns(t0 - 1'000'000), Wake::Deadline);  // past: at once
  const std::int64_t deadline = mono_ns() + 3'000'000;
  EXPECT_EQ(sleep_until_ns(deadline), Wake::Deadline);
  EXPECT_GE(mono_ns(), deadline);
  EXPECT_NEAR(mono_s(), 1e-9 * static_cast<double>(mono_ns()), 1e-3);
}

TEST(Realtime, WaitNextPeriodRecordsTheWakeUp) {
  Pacer p(2'000'000);
  p.start(mono_ns());
  for (int i = 0; i < 3; ++i) {
    const std::int64_t wake = wait_next_period(p, [] { return false; });
    EXPECT_GE(wake, p.deadline_ns());
    p.finished(mono_ns());
  }
  EXPECT_EQ(p.latency().count(), 3u);
}

TEST(Realtime, ASignalEndsTheWaitWhenStopSaysSo) {
  clear_stop_signal();
  install_stop_signals();
  Pacer p(5'000'000'000);  // 5 s: the signal must cut it short
  p.start(mono_ns());
  const pthread_t self = pthread_self();
  std::thread t([self] {
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    pthread_kill(self, SIGTERM);
  });
  const auto t0 = std::chrono::steady_clock::now();
  const std::int64_t wake = wait_next_period(p, [] { return stop_signal() != 0; });
  t.join();
  EXPECT_EQ(wake, -1);
  EXPECT_EQ(stop_signal(), SIGTERM);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(2));
  EXPECT_EQ(p.latency().count(), 0u);
  clear_stop_signal();
  EXPECT_EQ(stop_signal(), 0);
}

TEST(Realtime, PriorityZeroAsksForNothing) {
  const RealtimeSetup s = enter_realtime(0);
  EXPECT_FALSE(s.fifo);
  EXPECT_FALSE(s.locked);
  EXPECT_EQ(s.sched, "other");
  EXPECT_EQ(s.error, "");
}

// --- progress file -----------------------------------------------------------------

TEST(JsonLine, IsOneParseableObjectALine) {
  JsonLine j;
  j.add("program", "gyro-rt").add("samples", std::uint64_t{18446744073709551615ULL}).add("neg", -3)
      .add("t_s", 1.25).add("nan", std::numeric_limits<double>::quiet_NaN()).add("final", true)
      .add("text", "a \"quoted\" \\ back\nslash");
  const std::string line = j.finish();
  ASSERT_EQ(line.back(), '\n');
  EXPECT_EQ(line.find('\n'), line.size() - 1);
  const json v = json::parse(line);
  EXPECT_EQ(v["program"], "gyro-rt");
  EXPECT_EQ(v["samples"].get<std::uint64_t>(), 18446744073709551615ULL);
  EXPECT_EQ(v["neg"], -3);
  EXPECT_DOUBLE_EQ(v["t_s"].get<double>(), 1.25);
  EXPECT_TRUE(v["nan"].is_null());
  EXPECT_EQ(v["final"], true);
  EXPECT_EQ(v["text"], "a \"quoted\" \\ backslash");
  EXPECT_EQ(std::string(j.finish()), line);  // finishing twice does not close twice
}

TEST(JsonLine, EmptyIsAnEmptyObjectAndOverflowIsNeverWritten) {
  JsonLine e;
  EXPECT_EQ(std::string(e.finish()), "{}\n");
  JsonLine big;
  const std::string v(300, 'x');
  for (int i = 0; i < 5; ++i) big.add("k", v.c_str());
  EXPECT_TRUE(big.overflowed());
  EXPECT_EQ(big.finish(), nullptr);
}

TEST(ProgressFile, AppendsLinesAndCountsWhatItCouldNotWrite) {
  const fs::path dir = fs::temp_directory_path() / ("gyro-progress-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path path = dir / "p.jsonl";
  std::ofstream(path) << "left over from an earlier run\n";
  {
    ProgressFile f;
    std::string err;
    ASSERT_TRUE(f.open(path.string(), err)) << err;
    for (std::uint64_t i = 0; i < 3; ++i) {
      JsonLine j;
      j.add("i", i).add("final", i == 2);
      EXPECT_TRUE(f.write(j));
    }
    JsonLine big;
    const std::string v(2000, 'x');
    big.add("k", v.c_str());
    EXPECT_FALSE(f.write(big));
    EXPECT_EQ(f.write_errors(), 1u);
  }
  std::ifstream in(path);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) EXPECT_EQ(json::parse(line)["i"], n++);
  EXPECT_EQ(n, 3);  // truncated at open
  ProgressFile bad;
  std::string err;
  EXPECT_FALSE(bad.open((dir / "no-such-dir" / "p.jsonl").string(), err));
  EXPECT_NE(err.find("cannot write"), std::string::npos) << err;
  JsonLine j;
  EXPECT_TRUE(bad.write(j));  // not open: nothing to do
  fs::remove_all(dir);
}

TEST(ProgressEvery, DueOncePerMultipleEvenWhenCountsJump) {
  ProgressEvery e(100);
  EXPECT_FALSE(e.due(0));
  EXPECT_FALSE(e.due(99));
  EXPECT_TRUE(e.due(100));
  EXPECT_FALSE(e.due(100));
  EXPECT_FALSE(e.due(150));
  EXPECT_TRUE(e.due(450));  // a jump: one line, next due at 500
  EXPECT_FALSE(e.due(499));
  EXPECT_TRUE(e.due(500));
  ProgressEvery never(0);
  EXPECT_FALSE(never.due(1'000'000));
}

// --- transport factory -------------------------------------------------------------

TEST(OpenTransport, UnknownTransportIsNamed) {
  bus::BusConfig c;
  c.transport = "carrier-pigeon";
  std::string err;
  EXPECT_EQ(open_transport(c, 0, {}, err), nullptr);
  EXPECT_NE(err.find("unknown transport \"carrier-pigeon\""), std::string::npos) << err;
}

TEST(OpenTransport, UdpNodeWithoutAPortIsRefused) {
  bus::BusConfig c;
  c.transport = "udp";
  c.udp_ports = {0, 0};
  std::string err;
  EXPECT_EQ(open_transport(c, 2, {}, err), nullptr);
  EXPECT_NE(err.find("node index 2"), std::string::npos) << err;
}

TEST(OpenTransport, UdpOpensTheNodesPort) {
  bus::BusConfig c;
  c.transport = "udp";
  c.udp_ports = {0, 0};  // 0: any free port
  std::string err;
  const auto t = open_transport(c, 1, {}, err);
  ASSERT_NE(t, nullptr) << err;
  EXPECT_NE(t->describe().find("udp"), std::string::npos) << t->describe();
}

TEST(OpenTransport, SocketCanOnAMissingInterfaceSaysWhy) {
  bus::BusConfig c;
  c.transport = "socketcan";
  c.interface = "nosuchcan7";
  std::string err;
  EXPECT_EQ(open_transport(c, 0, runner_ids(c), err), nullptr);
  EXPECT_NE(err.find("socketcan"), std::string::npos) << err;
}

TEST(OpenTransport, EachProcessFiltersTheFramesItActsOn) {
  bus::BusConfig c;
  EXPECT_EQ(runner_ids(c), (std::vector<std::uint32_t>{c.ids.sample, c.ids.command}));
  EXPECT_EQ(emulator_ids(c), (std::vector<std::uint32_t>{c.ids.command, c.ids.drive}));
}

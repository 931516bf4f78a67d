// gyro-bench: Google Benchmark timings of the hot paths (not timed tests; nothing here
// asserts a time).  The device is the paper's: h/kn = 10 %, alpha = 10 deg, trimmed by
// solve_optimal_trim, Omega = 300 rad/s, full nonlinear electrostatics and kinematics.
//
//   BM_Rhs                    one Plant::derivatives evaluation
//   BM_ControlStep            DualStageController::update + electrode_voltages (feedback on)
//   BM_IdentifyPaper          identify_paper on a 10 ms, 1 MHz record (1 nm white noise)
//   BM_IdentifyPrecise        identify_precise on the same record
//   BM_Scenario10ms           sim::run_scenario on fig11_case(Case::d) (feedforward only)
//   BM_Integrate10msOneShot   the same device and constant voltages, one
//                             ExponentialIntegrator (the offline simulator's), one advance
//                             per 1 MHz output sample: the peer of one scipy solve_ivp call
//                             with t_eval (tools/bench/peer_solve_ivp.py)
//   BM_Integrate10msOneShotRkf78   (context) the same with the RKF78 Integrator (the
//                             emulator's, and the reference the one-shot must agree with)
//   BM_Integrate10msSingleAdvance  (context) one RKF78 advance over the whole 10 ms, no
//                             outputs: what the 1 MHz output grid costs the stepper
//   BM_FrontEndTick           one FrontEndBoard::tick() (100 inner samples at 200 kHz: plant,
//                             read-out, PLL, averages, energy and quadrature loops) in Run on
//                             a device trimmed to h/kn = 1e-3 under 300 rad/s; the counter
//                             cpu_s_per_device_s is the CPU time per device second
//
// The case-(d) voltages and the one-shot's final state go into the JSON context
// (case_d_*, computed once in main before the runs), so tools/bench/run-bench.sh can give the peer the same voltages and check
// that both computed the same trajectory.
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "gyro/frontend/board.hpp"
#include "studies.hpp"

namespace {

using namespace gyro;

// The paper's device (mechanical part), as gyro-sim paper builds it.
DeviceParams paper_device() {
  const sim::PaperSetup ps;
  DeviceParams dev;
  dev.h_N_per_m = ps.h_rel * dev.kn_N_per_m;
  dev.alpha_rad = deg2rad(ps.alpha_deg);
  return dev;
}

const TrimSolution& paper_trim() {
  static const TrimSolution trim = solve_optimal_trim(paper_device());
  return trim;
}

sim::ScenarioSpec case_spec(sim::Case c) {
  return sim::fig11_case(c, sim::PaperSetup{}, paper_trim());
}

const Record& noisy_record() {
  static const Record r = [] {
    Record rec = sim::simulate_record(paper_device(), sim::RecordSpec{});
    sim::add_white_noise(rec, 1e-9, 42);
    return rec;
  }();
  return r;
}

std::string num(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// One 10 ms integration of case (d) at 1 MHz output.  Returns the final state.
struct OneShot {
  State u_end;
  long steps = 0;
  StepStatus status = StepStatus::Ok;
};
template <class Integ>
OneShot integrate_one_shot(const sim::ScenarioSpec& s, std::vector<double>& x,
                           std::vector<double>& y) {
  const Plant plant(s.device, s.rotation);
  Integ integ;
  PlantInput in;
  in.V = electrode_voltages(s.feedforward);  // constant: feedforward only
  const double dt = 1.0 / s.control_rate_Hz;
  const auto n = static_cast<long>(std::llround(s.T_s * s.control_rate_Hz));
  State u = s.u0;
  OneShot r;
  x[0] = u[0];
  y[0] = u[1];
  for (long k = 0; k < n; ++k) {
    r.status = integ.advance(plant, u, static_cast<double>(k) * dt, dt, in);
    if (r.status != StepStatus::Ok) break;
    x[k + 1] = u[0];
    y[k + 1] = u[1];
  }
  r.u_end = u;
  r.steps = integ.steps();
  return r;
}

void BM_Rhs(benchmark::State& st) {
  const auto s = case_spec(sim::Case::d);
  const Plant plant(s.device, s.rotation);
  PlantInput in;
  in.V = electrode_voltages(s.feedforward);
  State u(0.08e-6, -0.03e-6, 2.1e-3, 4.0e-3);
  double t = 1.234e-3;
  for (auto _ : st) {
    benchmark::DoNotOptimize(u);
    benchmark::DoNotOptimize(t);
    State du = plant.derivatives(t, u, in);
    benchmark::DoNotOptimize(du);
  }
}
BENCHMARK(BM_Rhs);

void BM_ControlStep(benchmark::State& st) {
  // Case (f): dual stage, feedback on (quadrature control + force-to-voltage inverse).
  const auto s = case_spec(sim::Case::f);
  DualStageController ctl({.el = s.device.el, .feedforward = s.feedforward, .feedback = true,
                           .quadrature = s.quadrature, .v_feedback_max_V = s.v_feedback_max_V});
  State u(0.08e-6, -0.03e-6, 2.1e-3, 4.0e-3);
  for (auto _ : st) {
    benchmark::DoNotOptimize(u);
    DriveVoltages v;
    const ControlStatus cs = ctl.update(u, v);
    ElectrodeVoltages V = electrode_voltages(v);
    benchmark::DoNotOptimize(cs);
    benchmark::DoNotOptimize(V);
  }
}
BENCHMARK(BM_ControlStep);

void BM_IdentifyPaper(benchmark::State& st) {
  const Record& r = noisy_record();
  const double m = paper_device().m_kg;
  Identified id;
  for (auto _ : st) {
    id = identify_paper(r, m);
    benchmark::DoNotOptimize(id);
  }
  st.counters["samples"] = static_cast<double>(r.size());
  st.counters["h_rel_pct"] = 100.0 * id.h_N_per_m / paper_device().kn_N_per_m;
}
BENCHMARK(BM_IdentifyPaper)->Unit(benchmark::kMicrosecond);

void BM_IdentifyPrecise(benchmark::State& st) {
  const Record& r = noisy_record();
  const DeviceParams dev = paper_device();
  Identified id;
  for (auto _ : st) {
    id = identify_precise(r, dev.m_kg, dev.kn_N_per_m);
    benchmark::DoNotOptimize(id);
  }
  st.counters["samples"] = static_cast<double>(r.size());
  st.counters["lm_iterations"] = id.iterations;  // "iterations" would clash in the JSON
  st.counters["h_rel_pct"] = 100.0 * id.h_rel();
}
BENCHMARK(BM_IdentifyPrecise)->Unit(benchmark::kMillisecond);

void BM_Scenario10ms(benchmark::State& st) {
  const auto s = case_spec(sim::Case::d);
  sim::ScenarioResult r;
  for (auto _ : st) {
    r = sim::run_scenario(s);
    benchmark::DoNotOptimize(r);
  }
  if (r.status != StepStatus::Ok) st.SkipWithError(to_string(r.status));
  st.counters["integrator_steps"] = static_cast<double>(r.integrator_steps);
  st.counters["control_periods"] = static_cast<double>(std::llround(s.T_s * s.control_rate_Hz));
}
BENCHMARK(BM_Scenario10ms)->Unit(benchmark::kMillisecond);

template <class Integ>
void integrate_10ms(benchmark::State& st, double evals_per_step) {
  const auto s = case_spec(sim::Case::d);
  const auto n = static_cast<std::size_t>(std::llround(s.T_s * s.control_rate_Hz)) + 1;
  std::vector<double> x(n), y(n);  // the t_eval output, preallocated
  OneShot r;
  for (auto _ : st) {
    r = integrate_one_shot<Integ>(s, x, y);
    benchmark::DoNotOptimize(x.data());
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  if (r.status != StepStatus::Ok) st.SkipWithError(to_string(r.status));
  st.counters["integrator_steps"] = static_cast<double>(r.steps);
  st.counters["rhs_evals_min"] = evals_per_step * static_cast<double>(r.steps);
  st.counters["outputs"] = static_cast<double>(n);
}

// Lawson RK4: 4 evaluations a step.
void BM_Integrate10msOneShot(benchmark::State& st) { integrate_10ms<ExponentialIntegrator>(st, 4.0); }
BENCHMARK(BM_Integrate10msOneShot)->Unit(benchmark::kMillisecond);

// RKF78: 13 stages a step.
void BM_Integrate10msOneShotRkf78(benchmark::State& st) { integrate_10ms<Integrator>(st, 13.0); }
BENCHMARK(BM_Integrate10msOneShotRkf78)->Unit(benchmark::kMillisecond);

void BM_Integrate10msSingleAdvance(benchmark::State& st) {
  const auto s = case_spec(sim::Case::d);
  const Plant plant(s.device, s.rotation);
  PlantInput in;
  in.V = electrode_voltages(s.feedforward);
  long steps = 0;
  StepStatus status = StepStatus::Ok;
  for (auto _ : st) {
    Integrator integ;
    State u = s.u0;
    status = integ.advance(plant, u, 0.0, s.T_s, in);
    benchmark::DoNotOptimize(u);
    steps = integ.steps();
  }
  if (status != StepStatus::Ok) st.SkipWithError(to_string(status));
  st.counters["integrator_steps"] = static_cast<double>(steps);
}
BENCHMARK(BM_Integrate10msSingleAdvance)->Unit(benchmark::kMillisecond);

}  // namespace

// The front-end emulator's hot path: what gyro-emulator in front-end mode spends per tick.
void BM_FrontEndTick(benchmark::State& st) {
  fe::FrontEndBoardConfig c;
  c.device = gyro::paper_device(0.001, 30);
  c.device.set_Q(1e4);
  c.rotation = RotationProfile::constant(300);
  fe::FrontEndBoard b(c);
  const double V = 3, m = c.device.m_kg;
  b.set_dc_voltages({V, V, V, V, V, V, V, V});
  b.set_mode(fe::Mode::Hold);
  const double G = feedback_force_map(c.device.el, DriveVoltages{V, 0, 0, 0, 0, 0})(0, 0);
  const double w = b.omega_eff_rad_s(), bw = 2 * kPi * 200, bwq = 2 * kPi * 500;
  b.set_pll(w / (2 * kPi), 200);
  b.set_energy_loop(1e-7, bw * 2 * m * w / G, bw * bw * 2 * m * w / (4 * G));
  b.set_quad_loop(true, bwq * m * w / G, bwq * bwq * m * w / (4 * G));
  b.set_mode(fe::Mode::Run);
  for (int i = 0; i < 40; ++i) b.tick();  // the pattern built and locked
  fe::Telemetry t;
  for (auto _ : st) {
    t = b.tick();
    benchmark::DoNotOptimize(t);
  }
  if (!(t.status & fe::kStatusPllLocked)) st.SkipWithError("the PLL is not locked");
  st.counters["inner_samples"] = b.inner_per_tick();
  st.counters["cpu_s_per_device_s"] = benchmark::Counter(1.0 / c.loop_rate_Hz,
      benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_FrontEndTick)->Unit(benchmark::kMicrosecond);

int main(int argc, char** argv) {
  // The voltages the peer must use (exact decimal round trip).
  const auto s = case_spec(sim::Case::d);
  benchmark::AddCustomContext("case_d_V_DC", num(s.feedforward.V_DC));
  benchmark::AddCustomContext("case_d_v_xx", num(s.feedforward.v_xx));
  benchmark::AddCustomContext("case_d_v_yy", num(s.feedforward.v_yy));
  benchmark::AddCustomContext("case_d_v_q", num(s.feedforward.v_q));
  benchmark::AddCustomContext("case_d_rate_rad_per_s", num(s.rotation.rate(0.0)));
  benchmark::AddCustomContext("case_d_T_s", num(s.T_s));
  // The context is written before the runs, so the reference results are computed here,
  // once, by the same code the benchmarks time.
  const auto n = static_cast<std::size_t>(std::llround(s.T_s * s.control_rate_Hz)) + 1;
  std::vector<double> x(n), y(n);
  const OneShot one = integrate_one_shot<ExponentialIntegrator>(s, x, y);
  benchmark::AddCustomContext("case_d_status", to_string(one.status));
  benchmark::AddCustomContext("case_d_x_end_m", num(one.u_end[0]));
  benchmark::AddCustomContext("case_d_y_end_m", num(one.u_end[1]));
  benchmark::AddCustomContext("case_d_xdot_end_m_per_s", num(one.u_end[2]));
  benchmark::AddCustomContext("case_d_ydot_end_m_per_s", num(one.u_end[3]));
  const OneShot ref = integrate_one_shot<Integrator>(s, x, y);
  benchmark::AddCustomContext("case_d_rkf78_x_end_m", num(ref.u_end[0]));
  benchmark::AddCustomContext("case_d_rkf78_y_end_m", num(ref.u_end[1]));
  const sim::ScenarioResult sc = sim::run_scenario(s);
  benchmark::AddCustomContext("case_d_scenario_x_end_m", num(sc.trace.x_m.back()));
  benchmark::AddCustomContext("case_d_scenario_y_end_m", num(sc.trace.y_m.back()));
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}

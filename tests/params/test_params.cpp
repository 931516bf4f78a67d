// The parameter-table facility (gyro/params/param_table.hpp) on a table of its own, and
// the tables of the real components: reader, unknown keys, ranges with file:line, --set,
// validation of structs built in code, and --print-config parsing back to the defaults.
#include <gtest/gtest.h>

#include <array>
#include <sstream>

#include "gyro/emulator/emulator_config.hpp"
#include "gyro/runner/runner_config.hpp"
#include "gyro/params/param_table.hpp"

using namespace gyro;
using params::Document;
using params::Table;

namespace {

struct Probe {
  double rate_Hz = 100;
  double gain = 0.5;
  std::uint64_t seed = 1;
  bool on = true;
  std::string mode = "a";
  std::vector<std::uint16_t> ports{1, 2};
  std::array<std::uint8_t, 3> map{0, 1, 2};
};

const Table<Probe>& probe() {
  static const auto t = [] {
    Table<Probe> t("probe", "a table for the tests");
    t.real("rate_Hz", &Probe::rate_Hz, "Hz", params::positive(), "a rate");
    t.real("gain", &Probe::gain, "1", params::between(0, 1), "a gain");
    t.integer<std::uint64_t>("seed", &Probe::seed, "", params::nonneg(), "a seed");
    t.flag("on", &Probe::on, "a switch");
    t.text("mode", &Probe::mode, {"a", "b"}, "a choice");
    t.integers<std::vector<std::uint16_t>>("ports", &Probe::ports, "", params::between(1, 65535), "ports");
    t.integers<std::array<std::uint8_t, 3>>("map", &Probe::map, "", params::between(0, 2), "a map");
    t.rule([](const Probe& p, const params::Check& c) {
      if (p.mode == "b" && p.gain > 0.9) c.fail("gain", "must be at most 0.9 in mode b");
    });
    return t;
  }();
  return t;
}

std::string read_error(const std::string& text, const std::vector<std::string>& sets = {}) {
  try {
    Probe p;
    Document(text, "p.toml", params::parse_overrides(sets)).read(probe(), p);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "(no error)";
}

Probe read(const std::string& text, const std::vector<std::string>& sets = {}) {
  Probe p;
  Document(text, "p.toml", params::parse_overrides(sets)).read(probe(), p);
  return p;
}

}  // namespace

TEST(Params, ReadsEveryKindAndKeepsDefaults) {
  const Probe p = read("[probe]\nrate_Hz = 200\nseed = 7\non = false\nmode = \"b\"\nports = [5, 6, 7]\nmap = [2, 1, 0]\n");
  EXPECT_EQ(p.rate_Hz, 200);  // an integer where a number is wanted
  EXPECT_EQ(p.gain, 0.5);     // not given: the default
  EXPECT_EQ(p.seed, 7u);
  EXPECT_FALSE(p.on);
  EXPECT_EQ(p.mode, "b");
  EXPECT_EQ(p.ports, (std::vector<std::uint16_t>{5, 6, 7}));
  EXPECT_EQ(p.map[0], 2);
  const auto given = Document("[probe]\nseed = 2\n", "p.toml").read(probe(), *std::make_unique<Probe>());
  EXPECT_EQ(given, (std::set<std::string>{"seed"}));
}

TEST(Params, ErrorsNameFileLineTableAndKey) {
  EXPECT_EQ(read_error("[probe]\nrate_Hz = 1\nrat_Hz = 2\n"), "p.toml:3: probe.rat_Hz: unknown key");
  EXPECT_EQ(read_error("[probe]\n\nrate_Hz = -1\n"), "p.toml:3: probe.rate_Hz: must be > 0 (got -1)");
  EXPECT_EQ(read_error("[probe]\ngain = 1.5\n"), "p.toml:2: probe.gain: must be 0 .. 1 (got 1.5)");
  EXPECT_EQ(read_error("[probe]\ngain = nan\n"), "p.toml:2: probe.gain: is NaN");
  EXPECT_EQ(read_error("[probe]\nrate_Hz = inf\n"), "p.toml:2: probe.rate_Hz: must be > 0 (got inf)");
  EXPECT_EQ(read_error("[probe]\nrate_Hz = \"fast\"\n"), "p.toml:2: probe.rate_Hz: must be a number");
  EXPECT_EQ(read_error("[probe]\nseed = 1.5\n"), "p.toml:2: probe.seed: must be an integer in 0..9007199254740992 (got 1.5)");
  EXPECT_EQ(read_error("[probe]\nseed = -1\n"), "p.toml:2: probe.seed: must be an integer in 0..9007199254740992 (got -1)");
  EXPECT_EQ(read_error("[probe]\non = 1\n"), "p.toml:2: probe.on: must be true or false");
  EXPECT_EQ(read_error("[probe]\nmode = \"c\"\n"), "p.toml:2: probe.mode: must be \"a\" or \"b\" (got \"c\")");
  EXPECT_EQ(read_error("[probe]\nports = [1, 1e9]\n"), "p.toml:2: probe.ports: elements must be integers");
  EXPECT_EQ(read_error("[probe]\nports = [1, 70000]\n"),
            "p.toml:2: probe.ports: elements must be integers in 1..65535 (got 70000)");
  EXPECT_EQ(read_error("[probe]\nmap = [0, 1]\n"), "p.toml:2: probe.map: must have 3 elements");
  EXPECT_EQ(read_error("[probe]\nmode = \"b\"\ngain = 0.95\n"), "p.toml:3: probe.gain: must be at most 0.9 in mode b");
  EXPECT_EQ(read_error("probe = 3\n"), "p.toml:1: probe: must be a table");
  EXPECT_EQ(read_error("[probe\n").rfind("p.toml:1:", 0), 0u);
  try {
    Document("[probe]\n[other]\nx = 1\n", "p.toml").check_tables({"probe"});
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()), "p.toml:2: other: unknown table or key");
  }
}

TEST(Params, SetOverridesAreTypedAndCheckedByTheSameTable) {
  const Probe p = read("[probe]\nmode = \"b\"\nrate_Hz = 5\n",
                       {"probe.rate_Hz=7.5", "probe.mode=a", "probe.ports=[9, 10]", "probe.on=false", "probe.mode=\"b\""});
  EXPECT_EQ(p.rate_Hz, 7.5);  // --set wins over the file
  EXPECT_EQ(p.mode, "b");     // the last --set wins; quoted or bare text
  EXPECT_EQ(p.ports, (std::vector<std::uint16_t>{9, 10}));
  EXPECT_FALSE(p.on);
  EXPECT_EQ(read("", {"probe.gain=0.25"}).gain, 0.25);  // no table in the file
  EXPECT_EQ(read_error("", {"probe.rate_Hz=0"}), "--set probe.rate_Hz=0: probe.rate_Hz: must be > 0 (got 0)");
  EXPECT_EQ(read_error("", {"probe.rate=1"}), "--set probe.rate=1: probe.rate: unknown key");
  EXPECT_EQ(read_error("", {"probe.on=yes"}).rfind("--set probe.on=yes: probe.on: not a TOML value", 0), 0u);
  EXPECT_EQ(read_error("", {"probe.on=1"}), "--set probe.on=1: probe.on: must be true or false");
  EXPECT_EQ(read_error("", {"probe.mode=c"}), "--set probe.mode=c: probe.mode: must be \"a\" or \"b\" (got \"c\")");
  EXPECT_EQ(read_error("", {"probe.mode=b", "probe.gain=0.95"}),
            "--set probe.gain=0.95: probe.gain: must be at most 0.9 in mode b");
  for (const char* bad : {"probe", "probe.rate_Hz", "rate_Hz=1", ".x=1", "probe.=1", "probe.a.b=1", "probe.x="}) {
    try {
      params::parse_override(bad);
      ADD_FAILURE() << bad;
    } catch (const ConfigError& e) {
      EXPECT_EQ(std::string(e.what()).rfind(std::string("--set ") + bad + ": ", 0), 0u) << e.what();
    }
  }
  try {
    Document("", "p.toml", params::parse_overrides({"prob.rate_Hz=1"})).check_tables({"probe"});
    ADD_FAILURE();
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()), "--set prob.rate_Hz=1: prob: unknown table");
  }
}

TEST(Params, ValidateChecksAStructBuiltInCode) {
  Probe p;
  EXPECT_NO_THROW(probe().validate(p));
  p.gain = 2;
  try {
    probe().validate(p);
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_EQ(std::string(e.what()), "probe.gain: must be 0 .. 1 (got 2)");
  }
  p.gain = 0.95;
  p.mode = "b";
  EXPECT_THROW(probe().validate(p), std::invalid_argument);
  RunnerConfig rc;
  EXPECT_NO_THROW(validate(rc));
  rc.sample_deadline_s = -1;
  try {
    validate(rc);
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("runner.sample_deadline_s"), std::string::npos) << e.what();
  }
}

// Every table's printed file parses back to the defaults, and the defaults pass validation.
TEST(Params, PrintConfigRoundTrip) {
  std::ostringstream os;
  params::print_toml(os, {&probe()}, "probe");
  const Probe p = read(os.str());
  const Probe d;
  EXPECT_EQ(p.rate_Hz, d.rate_Hz);
  EXPECT_EQ(p.ports, d.ports);
  EXPECT_EQ(p.mode, d.mode);

  std::vector<const params::TableBase*> all = emu::emulator_tables();
  all.push_back(&runner_table());
  std::ostringstream file;
  params::print_toml(file, all, "everything");
  const std::string text = file.str();
  EXPECT_NE(text.find("[loop]\n"), std::string::npos);
  EXPECT_NE(text.find("# h_N_per_m = 0.0"), std::string::npos);  // alternatives commented out
  EXPECT_NE(text.find("#   [[rotation.step]]"), std::string::npos);
  const emu::EmulatorConfig e = emu::parse_emulator_config(text, "printed.toml");
  const RunnerSetup r = parse_runner_setup(text, "printed.toml");
  const emu::EmulatorOptions eo;
  EXPECT_EQ(e.emulator.noise_m, eo.noise_m);
  EXPECT_EQ(e.emulator.seed, eo.seed);
  EXPECT_EQ(e.emulator.control_rate_Hz, eo.control_rate_Hz);
  EXPECT_EQ(e.bus.udp_ports, bus::BusConfig{}.udp_ports);
  EXPECT_EQ(e.bus.ids.angle, bus::BusConfig{}.ids.angle);
  EXPECT_EQ(e.model.device.m_kg, DeviceParams{}.m_kg);
  EXPECT_EQ(e.model.rotation.rate(1e-3), 0.0);  // rate_rad_per_s = 0.0 given: a constant 0
  const RunnerConfig rd;
  EXPECT_EQ(r.runner.status_every, rd.status_every);
  EXPECT_EQ(r.runner.estimator_accel_noise_m_per_s2, rd.estimator_accel_noise_m_per_s2);
  EXPECT_EQ(r.runner.lockstep, rd.lockstep);
  for (const auto* t : all) EXPECT_NO_THROW(t->validate_erased(t->defaults(), t->name() + ".")) << t->name();
}

TEST(Params, EveryRunnerFieldIsAKey) {
  // Changing each [runner] key through --set changes the runner's configuration.
  const RunnerSetup d = parse_runner_setup("", "r.toml");
  const RunnerSetup s = parse_runner_setup("", "r.toml", params::parse_overrides({
      "runner.lockstep_retry_s=0", "runner.settle_s=1e-3", "runner.ramp_s=2e-3", "runner.verify_deflect_m=2e-8",
      "runner.quiet_s=1e-3", "runner.quiet_rate_per_s=1e3", "runner.estimator_accel_noise_m_per_s2=100",
      "runner.v_feedback_max_V=3", "runner.status_every=100", "runner.angle_every=10", "runner.node=1",
      "loop.control_rate_Hz=100000", "loop.mode=realtime"}));
  EXPECT_EQ(s.runner.lockstep_retry_s, 0);
  EXPECT_EQ(s.runner.settle_s, 1e-3);
  EXPECT_EQ(s.runner.ramp_s, 2e-3);
  EXPECT_EQ(s.runner.verify_deflect_m, 2e-8);
  EXPECT_EQ(s.runner.quiet_s, 1e-3);
  EXPECT_EQ(s.runner.quiet_rate_per_s, 1e3);
  EXPECT_EQ(s.runner.estimator_accel_noise_m_per_s2, 100);
  EXPECT_EQ(s.runner.v_feedback_max_V, 3);
  EXPECT_EQ(s.runner.status_every, 100);
  EXPECT_EQ(s.runner.angle_every, 10);
  EXPECT_EQ(s.runner.node, 1u);
  EXPECT_EQ(s.runner.control_rate_Hz, 100000);
  EXPECT_FALSE(s.runner.lockstep);
  EXPECT_TRUE(d.runner.lockstep);
  auto err = [](const std::string& text) {
    try {
      parse_runner_setup(text, "r.toml");
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  EXPECT_EQ(err("[runner]\nnode = -1\n"), "r.toml:2: runner.node: must be an integer in 0..999999 (got -1)");
  EXPECT_EQ(err("[runner]\nnode = 2\n"), "r.toml:2: runner.node: must index bus.udp_ports (2 ports, got 2)");
  EXPECT_EQ(err("[runner]\nrecord_s = 1e6\n"),
            "r.toml:2: runner.record_s: times loop.control_rate_Hz must be at most 1e8 samples");
  EXPECT_EQ(err("[runner]\ntrim_margin_N_per_m = 0\n"), "r.toml:2: runner.trim_margin_N_per_m: must be > 0 (got 0)");
  EXPECT_EQ(err("[runner]\ncontrol_rate_Hz = 1\n"), "r.toml:2: runner.control_rate_Hz: unknown key");
  EXPECT_EQ(err("[emulator]\nbogus = 1\n"), "(no error)");  // the emulator's table: not the runner's to judge
}

TEST(Params, RunnerBudgetsTheEmulatorsTruthRateFromTheFileAndSet) {
  // The bus budget counts DeviceTruth at frontend.loop_rate_Hz / emulator.truth_every; a
  // --set changes it as it changes the emulator (gyro-hil demo's truth every tick).
  const std::string text = "[frontend]\nloop_rate_Hz = 2000\n[emulator]\ntruth_every = 20\n";
  EXPECT_EQ(parse_runner_setup("", "r.toml").truth_rate_Hz, 100.0);  // docs/frontend.md §7's default
  EXPECT_EQ(parse_runner_setup(text, "r.toml").truth_rate_Hz, 100.0);
  EXPECT_EQ(parse_runner_setup(text, "r.toml", params::parse_overrides({"emulator.truth_every=1"})).truth_rate_Hz,
            2000.0);
  EXPECT_EQ(parse_runner_setup(text, "r.toml", params::parse_overrides({"emulator.truth_every=1",
                                                                        "emulator.truth_every=0"})).truth_rate_Hz,
            0.0);  // the last --set wins; 0: never
  EXPECT_EQ(parse_runner_setup("", "r.toml", params::parse_overrides({"emulator.truth_every=4"})).truth_rate_Hz, 500.0);
}

TEST(Params, TheOneConfigurationServesEveryProgram) {
  const std::string path = std::string(GYRO_SOURCE_DIR) + "/config/gyro-hil.toml";
  const RunnerSetup r = load_runner_setup(path);
  const emu::EmulatorConfig e = emu::load_emulator_config(path);
  EXPECT_EQ(r.runner.node, 0u);
  EXPECT_EQ(e.emulator.node, 1u);
  EXPECT_EQ(r.runner.control_rate_Hz, e.emulator.control_rate_Hz);  // one [loop] for both
  EXPECT_EQ(r.bus.udp_ports.size(), 3u);
  // [frontend] is read by both (docs/frontend.md), and skipped by gyro-sim (its list)
  EXPECT_EQ(r.frontend.loop_rate_Hz, e.frontend.loop_rate_Hz);
  EXPECT_EQ(r.frontend.st_min_us, 600u);
  EXPECT_FALSE(r.loop.frontend());
  EXPECT_NO_THROW(load_model_config(path, {"bus", "loop", "frontend", "emulator", "runner", "demo", "analyze"}));
}

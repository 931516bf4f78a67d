#!/usr/bin/python3
"""End-to-end hidden-effect tests of `gyro-analyze discrepancy`.

Each case draws a device from a seeded random range, hides the effect(s) in it, makes a
record with the emulator -- as a CSV (gyro-emulator --record-csv) or as a candump -L log
of a calibration over the UDP bus (gyro-hil record: settle, electrostatic deflection,
ring-down, with the runner's drive frames) -- and runs the analyzer on it with the same
configuration file.  It then checks the JSON: the causes named (exactly), the recovered
parameters (tau within 5 %, theta_tau within 5 deg, k3 and drift within 10 %, mu within
15 %, read-out offsets within 3 % + 0.02 nm, the y pick-off's gain within 0.003 and skew
within 0.1 deg) and the held-out gain (>= 2 when a mechanical effect is hidden; a read-out effect must
leave the held-out part explained to the noise, with a gain >= 1.2); that nothing is
left unexplained, except in the case that hides something outside the library (a pickup
line added to the CSV), which must name no cause and report the line; and, where the
pattern stays put, that the pick-off mismatch is said to be unobservable and the record
to show one mode only (kn and h then not determined separately), a caveat no other
record carries.
    discrepancy_cli.py BUILD SOURCE --case NAME [--out DIR]     (--list: the cases)"""
import argparse
import json
import math
import os
import random
import re
import subprocess
import sys

A = 1e-7  # release / deflection amplitude (m)
KN, M = 1.55, 4.10e-10
WN = math.sqrt(KN / M)

# name: (effects, transport, Q range, seed[, options])
#   options: rate (rad/s range of a constant rotation), static (released along a stiffness
#   axis, no rotation: the pattern stays put), line (a pickup line added to the record).
CASES = {
    "csv_none": ([], "csv", (2000, 20000), 101),
    "csv_anisodamping": (["anisodamping"], "csv", (2000, 5000), 102),
    "csv_cubic": (["cubic_stiffness"], "csv", (1500, 4000), 103),
    "csv_drift": (["stiffness_drift"], "csv", (2000, 5000), 104),
    "csv_nldamping": (["nonlinear_damping"], "csv", (2000, 5000), 105),
    "csv_aniso_cubic": (["anisodamping", "cubic_stiffness"], "csv", (800, 1500), 106),
    "csv_drift_nldamping": (["stiffness_drift", "nonlinear_damping"], "csv", (800, 1500), 107),
    "bus_none": ([], "bus", (2000, 20000), 201),
    "bus_anisodamping": (["anisodamping"], "bus", (2000, 5000), 202),
    "bus_cubic_drift": (["cubic_stiffness", "stiffness_drift"], "bus", (700, 1200), 203),
    # The read-out chain: an offset in a CSV and in a bus log (the runner's calibration
    # does not zero it), a pick-off mismatch on a rotating device, the same mismatch where
    # the pattern stays put, a rotating device with nothing hidden, and a pickup line that
    # no library effect explains.
    "csv_offset": (["readout_offset"], "csv", (2000, 20000), 111),
    "bus_offset": (["readout_offset"], "bus", (2000, 20000), 211),
    "csv_pickoff_rotating": (["pickoff_mismatch"], "csv", (2000, 20000), 112, {"rate": (100, 300)}),
    "bus_pickoff_rotating": (["pickoff_mismatch"], "bus", (2000, 20000), 212, {"rate": (100, 300)}),
    "csv_pickoff_static": ([], "csv", (2000, 5000), 113, {"static": True, "hidden": ["pickoff_mismatch"]}),
    "csv_none_rotating": ([], "csv", (2000, 20000), 114, {"rate": (100, 300)}),
    "csv_unexplained_line": ([], "csv", (2000, 20000), 115, {"line": True}),
    # The benchmark of the issue: a 0.2 s record at 200 kHz (40001 samples), two effects.
    "bench_0p2s": (["cubic_stiffness", "stiffness_drift"], "csv", (2000, 4000), 301),
}
# Record lengths other than 0.1 s: the benchmark's; the one-mode record's fits wander
# along its kn-h valley (the nonlinear damping candidate alone took 21 s on 0.1 s), and
# 50 ms show what the case is about.
SECONDS = {"bench_0p2s": 0.2, "csv_pickoff_static": 0.05}
BENCH = {"bench_0p2s"}


def draw_readout(effects, g):
    """The read-out chain's [emulator] keys.  Offsets 0.5-5 nm a channel, either sign: from
    about the noise (a board trims its C/V offset to that) to 5 % of the 0.1 um
    amplitude.  The y pick-off's gain 2-10 % off x's (electrode gap and C/V gain
    tolerances) and its axis 0.5-3 deg (lithographic alignment of the pick-off electrodes)."""
    ro = {}
    if "readout_offset" in effects:
        ro["readout_offset_x_m"] = g.uniform(0.5e-9, 5e-9) * g.choice([-1, 1])
        ro["readout_offset_y_m"] = g.uniform(0.5e-9, 5e-9) * g.choice([-1, 1])
    if "pickoff_mismatch" in effects:
        ro["pickoff_gain_y"] = 1 + g.uniform(0.02, 0.10) * g.choice([-1, 1])
        ro["pickoff_skew_deg"] = g.uniform(0.5, 3.0) * g.choice([-1, 1])
    return ro


def draw(effects, qr, seed, opts=None):
    opts = opts or {}
    g = random.Random(seed)
    # A rotating device is one trimmed for whole-angle operation (h/kn 0.05-0.5 %): an
    # untrimmed 3 % split at these rates locks the pattern to a stiffness axis.
    hr = (0.0005, 0.005) if "rate" in opts else (0.003, 0.03)
    d = {"h_rel": g.uniform(*hr), "alpha_deg": g.uniform(5, 40)}
    if opts.get("static"):
        d["alpha_deg"] = 0.0  # released along x, a stiffness axis: one mode, the axis stays put
    Q = g.uniform(*qr)
    noise = g.uniform(0.2e-9, 0.7e-9)
    strength = 2.0 if len(effects) == 2 and "stiffness_drift" in effects and "cubic_stiffness" in effects else 1.0
    if "anisodamping" in effects:
        lbar = WN / Q
        r = min(0.9, strength * g.uniform(0.4, 0.8))
        d["tau1_s"] = 2 / (lbar * (1 + r))
        d["tau2_s"] = 2 / (lbar * (1 - r))
        # within 20 deg of a stiffness axis: the modal decay rates then differ by
        # rho cos 2(alpha - theta) (near 45 deg the mismatch all but vanishes from the record)
        d["theta_tau_deg"] = d["alpha_deg"] + g.uniform(-20, 20) + g.choice([0, 90])
    else:
        d["Q"] = Q
    if "cubic_stiffness" in effects:
        d["k3_N_per_m3"] = strength * g.uniform(3e-4, 1e-3) * KN * 8 / (3 * A * A)
    if "stiffness_drift" in effects:
        d["dkn_per_s"] = strength * g.uniform(5e-3, 2e-2) * g.choice([-1, 1])
    if "nonlinear_damping" in effects:
        d["mu_per_m2"] = strength * g.uniform(2.0, 4.0) / (A * A)
    ro = draw_readout(effects + opts.get("hidden", []), g)
    rate = g.uniform(*opts["rate"]) if "rate" in opts else 0.0
    # A pickup line (outside the library): 0.5-3 kHz, 1-3 nm on x, 0.3-1 of that on y, as a
    # switching regulator or a mains harmonic couples into the C/V stage.
    line = (g.uniform(500, 3000), g.uniform(1e-9, 3e-9), g.uniform(0.3, 1.0), g.uniform(0, 2 * math.pi)) \
        if opts.get("line") else None
    return d, noise, g.randrange(1, 2**31), ro, rate, line


def config_text(source, device, noise, seed, transport, readout=None, rate=0.0):
    """config/gyro-hil.toml with the drawn [device], no rotation, and the runner recording long."""
    with open(os.path.join(source, "config", "gyro-hil.toml")) as f:
        text = f.read()
    dev = "[device]\nm_kg = %r\nkn_N_per_m = %r\n" % (M, KN) + "".join("%s = %r\n" % kv for kv in device.items())

    def sub1(pattern, repl, text, flags=0):
        # Each edit must hit exactly once: a pattern that no longer matches the file would
        # otherwise leave the record drawn with the file's defaults, silently.
        out, n = re.subn(pattern, lambda m: repl, text, count=1, flags=flags)
        if n != 1:
            raise SystemExit("config/gyro-hil.toml: no match for %r" % pattern)
        return out

    text = sub1(r"^\[device\].*?(?=\n\[electrodes\])", dev.rstrip("\n"), text, re.S | re.M)
    text = sub1(r"(?m)^rate_rad_per_s = [0-9.]+", "rate_rad_per_s = %r" % rate, text)
    for key, v in (readout or {}).items():
        text = sub1(r"(?m)^%s = \S+" % key, "%s = %r" % (key, v), text)
    text = sub1(r"(?m)^noise_m = 1e-9\b", "noise_m = %r" % noise, text)
    text = sub1(r"(?m)^seed = 1\b", "seed = %d" % seed, text)
    text = sub1(r"(?m)^x0_m = 0\.0\b", "x0_m = %r" % (A if transport == "csv" else 0.0), text)
    # The runner's calibration record outlasts the recording: the log is settle, ramp and ring-down.
    text = sub1(r"(?m)^\[runner\][^\n]*\n", "[runner]\nrecord_s = 0.5\ndeflect_x_m = %r\n" % A, text)
    return text


def run(cmd, log):
    with open(log, "w") as f:
        p = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, timeout=600)
    if p.returncode != 0:
        sys.stdout.write(open(log).read())
        raise SystemExit("FAIL: %s exited %d" % (" ".join(cmd), p.returncode))


def add_line(path, line):
    """Adds the pickup line to the CSV record's x and y columns, in place."""
    f, ax, ry, ph = line
    with open(path) as fh:
        rows = fh.read().splitlines()
    head = [i for i, r in enumerate(rows) if not r.startswith("#")][0]  # the column names
    cols = rows[head].split(",")
    it, ix, iy = cols.index("t"), cols.index("x"), cols.index("y")
    for i in range(head + 1, len(rows)):
        c = rows[i].split(",")
        t = float(c[it])
        c[ix] = repr(float(c[ix]) + ax * math.cos(2 * math.pi * f * t + ph))
        c[iy] = repr(float(c[iy]) + ry * ax * math.sin(2 * math.pi * f * t + ph))
        rows[i] = ",".join(c)
    with open(path, "w") as fh:
        fh.write("\n".join(rows) + "\n")


def angle_diff_mod_180(a, b):
    d = (a - b) % 180.0
    return d - 180.0 if d > 90.0 else d


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("build")
    ap.add_argument("source")
    ap.add_argument("--case")
    ap.add_argument("--out", default="/tmp/discrepancy_cli")
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args()
    if a.list:
        print("\n".join(CASES))
        return
    effects, transport, qr, seed, *rest = CASES[a.case]
    opts = rest[0] if rest else {}
    out = os.path.join(a.out, a.case)
    os.makedirs(out, exist_ok=True)
    device, noise, emu_seed, readout, rate, line = draw(effects, qr, seed, opts)
    cfg = os.path.join(out, "device.toml")
    with open(cfg, "w") as f:
        f.write(config_text(a.source, device, noise, emu_seed, transport, readout, rate))
    print("case %s: %s record, hidden %s\n  device %s, noise %.2f nm\n  read-out %s, rate %.1f rad/s%s" %
          (a.case, transport, effects + opts.get("hidden", []) or "nothing", device, noise * 1e9, readout or "ideal",
           rate, ", pickup line %.1f Hz, %.2f nm" % (line[0], line[1] * 1e9) if line else ""))
    if transport == "csv":
        rec = os.path.join(out, "record.csv")
        run([os.path.join(a.build, "bin", "gyro-emulator"), "--config", cfg, "--record-csv", rec,
             "--record-s", str(SECONDS.get(a.case, 0.1))], os.path.join(out, "record.out"))
        if line:
            add_line(rec, line)
    else:
        run([os.path.join(a.build, "bin", "gyro-hil"), "record", "--config", cfg, "--seconds", "0.1",
             "--transport", "udp", "--out", out], os.path.join(out, "record.out"))
        rec = os.path.join(out, "bus.log")
    res = os.path.join(out, "analysis.json")
    run([os.path.join(a.build, "bin", "gyro-analyze"), "discrepancy", rec, "--config", cfg, "--json", res,
         "--plots", os.path.join(out, "plots")], os.path.join(out, "analyze.out"))
    with open(os.path.join(out, "analyze.out")) as f:
        report = f.read()
    sys.stdout.write(report[report.find("3. Causes"):] if "3. Causes" in report else report)
    j = json.load(open(res))
    p, v = j["parameters"], j["validation"]
    fails = []

    def near(name, got, want, tol):
        ok = got is not None and abs(got / want - 1) <= tol
        print("  %-13s %12.5g  true %12.5g  %s" % (name, got if got is not None else float("nan"), want,
                                                   "ok" if ok else "OUT (tolerance %g %%)" % (100 * tol)))
        if not ok:
            fails.append(name)

    if sorted(j["causes"]) != sorted(effects):
        fails.append("causes %s, hidden %s" % (j["causes"], effects))
    print("  causes named: %s (hidden: %s)" % (j["causes"] or "none", effects or "none"))
    if "anisodamping" in effects:
        t1, t2, th = device["tau1_s"], device["tau2_s"], device["theta_tau_deg"]
        if t1 > t2:
            t1, t2, th = t2, t1, th + 90
        near("tau1_s", p.get("tau1_s"), t1, 0.05)
        near("tau2_s", p.get("tau2_s"), t2, 0.05)
        dth = angle_diff_mod_180(p.get("theta_tau_deg", 1e9), th)
        print("  %-13s %12.3f  true %12.3f  %s" % ("theta_tau_deg", p.get("theta_tau_deg", float("nan")), th,
                                                   "ok" if abs(dth) < 5 else "OUT (5 deg)"))
        if abs(dth) >= 5:
            fails.append("theta_tau")
    for key, name, tol in (("k3_N_per_m3", "cubic_stiffness", 0.10), ("dkn_per_s", "stiffness_drift", 0.10),
                           ("mu_per_m2", "nonlinear_damping", 0.15)):
        if name in effects:
            near(key, p.get(key), device[key], tol)

    def within(name, got, want, tol):
        ok = got is not None and abs(got - want) <= tol
        print("  %-13s %12.6g  true %12.6g  %s" % (name, got if got is not None else float("nan"), want,
                                                   "ok" if ok else "OUT (tolerance %g)" % tol))
        if not ok:
            fails.append(name)

    if "readout_offset" in effects:
        for ch in "xy":
            want = readout["readout_offset_%s_m" % ch]
            within("offset_%s_m" % ch, p.get("offset_%s_m" % ch), want, 0.03 * abs(want) + 0.02e-9)
    if "pickoff_mismatch" in effects:
        within("gain_y_over_x", p.get("gain_y_over_x"), readout["pickoff_gain_y"], 0.003)
        within("skew_deg", p.get("skew_deg"), readout["pickoff_skew_deg"], 0.1)
    obs = {o["effect"]: o for o in j["observability"]}
    un = j["unexplained"]
    print("  unexplained: %s" % un["note"])
    for r in j["rejected"]:
        print("  rejected: %s: %s" % (r["model"], r["reason"]))
    if line:
        if un["significant"] is not True:
            fails.append("the pickup line is not reported as unexplained")
        best = min(un["lines"], key=lambda l: abs(l["frequency_Hz"] - line[0]), default=None)
        if best is None or abs(best["frequency_Hz"] - line[0]) > 2.0 or \
                abs(best["amplitude_x_m"] / line[1] - 1) > 0.1:
            fails.append("pickup line %.1f Hz / %.2f nm not among the lines %s" % (line[0], line[1] * 1e9, un["lines"]))
        else:
            print("  line found: %.2f Hz (true %.2f), x %.3f nm (true %.3f)" %
                  (best["frequency_Hz"], line[0], best["amplitude_x_m"] * 1e9, line[1] * 1e9))
    elif un["significant"] is not False:
        fails.append("unexplained excess where the library explains the record: " + un["note"])
    for c in j["caveats"]:
        print("  the record cannot tell: " + c)
    one_mode = any(c.startswith("one mode only") for c in j["caveats"])
    if one_mode != bool(opts.get("static")):
        fails.append("one-mode caveat %s, released %s" % (one_mode, "along an axis" if opts.get("static") else "off-axis"))
    if opts.get("static"):
        po = obs["pickoff_mismatch"]
        print("  pickoff_mismatch: observable %s: %s" % (po["observable"], po["why"]))
        if po["observable"] is not False:
            fails.append("the pick-off mismatch is called observable where the pattern stays put")
    if "pickoff_mismatch" in effects and obs["pickoff_mismatch"]["observable"] is not True:
        fails.append("the named pick-off mismatch is not called observable")
    print("  gain %.2f (held-out rms %.3f nm -> %.3f nm), BIC %.1f -> %.1f, %.1f s" %
          (v["gain"], v["rms_nominal_m"] * 1e9, v["rms_extended_m"] * 1e9, v["criterion"]["nominal"],
           v["criterion"]["extended"], j["elapsed_s"]))
    mechanical = [e for e in effects if e not in ("readout_offset", "pickoff_mismatch")]
    if mechanical and not v["gain"] >= 2.0:
        fails.append("gain %.2f < 2" % v["gain"])
    # A read-out effect of a few per cent stays of the noise's size: the held-out part must
    # be explained to the noise instead of a twofold gain.
    if effects and not mechanical and not (v["gain"] >= 1.2 and v["rms_extended_m"] < 1.05 * un["noise_m"]):
        fails.append("gain %.2f, held-out rms %.3f nm against %.3f nm of noise" %
                     (v["gain"], v["rms_extended_m"] * 1e9, un["noise_m"] * 1e9))
    if not effects and v["gain"] != 1.0:
        fails.append("gain %.3f without a cause" % v["gain"])
    if a.case in BENCH:
        print("benchmark: %d samples (%.2f s at %.0f Hz) analysed in %.1f s on %d cores (the issue's limit: 30 s)" %
              (j["record"]["samples"], j["record"]["duration_s"], j["record"]["fs_Hz"], j["elapsed_s"],
               os.cpu_count()))
    if fails:
        raise SystemExit("FAIL: " + "; ".join(fails))
    print("PASS")


if __name__ == "__main__":
    main()

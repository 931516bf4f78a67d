#!/usr/bin/python3
"""gyro-rt in front-end mode (lockstep, UDP bus) against the independent front end.

    run_gyro_rt_frontend.py GYRO_RT CONFIG OUT_DIR [--operate-s S] [--drop-segment K]

Starts the front end (tests/frontend_py/independent_frontend.py) and gyro-rt with
loop.link = "frontend" on two free UDP ports, lets gyro-rt calibrate, trim and operate
(--start, auto_operate), has the front end send Command Stop after S device seconds of
OPERATE, and checks:

- both processes exit 0 within their time limits (a hang fails);
- gyro-rt's Status went CALIBRATE -> TRIM -> OPERATE and never FAULT;
- its first IdentifiedParams (valid) give h within H_TOL of the front end's h, alpha
  within ALPHA_TOL_DEG, and k_n within KN_TOL;
- its verification (IdentifiedParams with the verified flag) shows |h|/k_n below
  runner.max_residual_h_rel (0.005);
- in OPERATE its angle followed the pattern: |(phi - phi0) - (theta - theta0)| stays
  below ANGLE_TOL_RAD over the window, with theta the pattern angle of the front end's
  plant state, and the rate estimate within RATE_TOL of Omega at the end;
- with --drop-segment K (the front end loses its K-th ISO-TP data frame once), that
  gyro-rt asked for the broken block again with RequestBlocks and got it.

Prints "frontend_gyro_rt: PASS ..." or "frontend_gyro_rt: FAIL: ..." (exit 1).
"""

import json
import math
import os
import socket
import subprocess
import sys
import time

H_TOL = 0.005           # relative, of h (0.5 %)
ALPHA_TOL_DEG = 0.1
KN_TOL = 0.002          # relative
ANGLE_TOL_RAD = 0.02
RATE_TOL = 0.02         # relative, of Omega
MAX_RESIDUAL_H_REL = 0.005
SETTLE_S = 0.02         # OPERATE time left out at its start (the pattern grows)

HERE = os.path.dirname(os.path.abspath(__file__))
DEVICE = {"m": 4.1e-10, "kn": 1.55, "h_rel": 0.10, "alpha_deg": 10.0, "Q": 10000.0,
          "rate_rad_s": 300.0}


def free_ports(n):
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def start(cmd, log_path):
    log = open(log_path, "w")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), log


def wait_all(procs, limit_s):
    """Waits for every process; kills those still running after limit_s (a hang)."""
    end = time.monotonic() + limit_s
    codes = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            codes[name] = "hang"
    return codes


def check_states(summary, rt_json, failures):
    """The Status frames the board saw, and gyro-rt's own list of states (--json)."""
    states = [s["state"] for s in summary["states"]]
    if 4 in states:
        failures.append("runner reached FAULT (states %s, fault codes %s)"
                        % (states, [s["fault_code"] for s in summary["states"]]))
    order = [s for s in states if s in (1, 2, 3)]
    if order[:1] != [1] or 2 not in order or 3 not in order \
            or order.index(2) > order.index(3):
        failures.append("Status frames not CALIBRATE -> TRIM -> OPERATE: %s" % states)
    try:
        report = json.load(open(rt_json))
    except (OSError, ValueError) as exc:
        failures.append("gyro-rt --json: %s" % exc)
        return states
    named = report.get("states", [])
    want = ["CALIBRATE", "TRIM", "OPERATE"]
    if [n for n in named if n in want] != want or "FAULT" in named:
        failures.append("gyro-rt states %s" % named)
    if report.get("fault") != "none":
        failures.append("gyro-rt fault %r" % report.get("fault"))
    return states


def check_params(summary, failures):
    dev = summary["device"]
    valid = [p for p in summary["params"] if p["flags"] & 0x01 and not p["flags"] & 0x02]
    verified = [p for p in summary["params"] if p["flags"] & 0x02]
    if not valid:
        failures.append("no valid IdentifiedParams frame")
        return None, None
    first = valid[0]
    h, alpha = first["h_N_per_m"], math.degrees(first["alpha_rad"])
    if h < 0:  # (h, alpha) and (-h, alpha + 90 deg) are the same device
        h, alpha = -h, alpha + 90.0
    d_alpha = (alpha - dev["alpha_deg"] + 90.0) % 180.0 - 90.0
    if abs(h / dev["h_N_per_m"] - 1) > H_TOL:
        failures.append("h %.6g N/m, truth %.6g" % (h, dev["h_N_per_m"]))
    if abs(d_alpha) > ALPHA_TOL_DEG:
        failures.append("alpha %.4f deg, truth %.4f" % (alpha, dev["alpha_deg"]))
    if abs(first["kn_N_per_m"] / dev["kn_N_per_m"] - 1) > KN_TOL:
        failures.append("kn %.6g N/m, truth %.6g" % (first["kn_N_per_m"], dev["kn_N_per_m"]))
    residual = None
    if not verified:
        failures.append("no verified IdentifiedParams frame (the trim's check)")
    else:
        residual = abs(verified[0]["h_N_per_m"]) / dev["kn_N_per_m"]
        if residual > MAX_RESIDUAL_H_REL:
            failures.append("residual |h|/kn %.4g after the trim" % residual)
    return (h, d_alpha, first), residual


def check_angle(summary, failures):
    valid = [a for a in summary["angles"] if a["flags"] & 0x01]
    if not valid:
        failures.append("no valid AngleRate")
        return None
    t0 = valid[0]["t_s"]
    window = [a for a in valid if a["t_s"] >= t0 + SETTLE_S]
    if not window or window[-1]["t_s"] - window[0]["t_s"] < 0.05:
        failures.append("OPERATE window too short (%d valid frames)" % len(valid))
        return None
    ref = window[0]
    worst = max(abs((a["phi"] - ref["phi"]) - (a["theta_true"] - ref["theta_true"]))
                for a in window)
    turned = window[-1]["theta_true"] - ref["theta_true"]
    rate = window[-1]["rate"]
    omega = summary["device"]["rate_rad_per_s"]
    if worst > ANGLE_TOL_RAD:
        failures.append("angle error %.4g rad over %.4g rad turned" % (worst, turned))
    if abs(rate / omega - 1) > RATE_TOL:
        failures.append("rate estimate %.5g rad/s, truth %.5g" % (rate, omega))
    return worst, turned, rate, window[-1]["t_s"] - ref["t_s"]


def run(gyro_rt, config, out_dir, operate_s, extra):
    os.makedirs(out_dir, exist_ok=True)
    fe_port, rt_port = free_ports(2)
    fe_json = os.path.join(out_dir, "frontend.json")
    fe_cmd = [sys.executable, os.path.join(HERE, "independent_frontend.py"),
              "--ports", "%d,%d" % (fe_port, rt_port), "--json", fe_json,
              "--operate-s", str(operate_s), "--max-wall-s", "250",
              "--m", str(DEVICE["m"]), "--kn", str(DEVICE["kn"]),
              "--h-rel", str(DEVICE["h_rel"]), "--alpha-deg", str(DEVICE["alpha_deg"]),
              "--Q", str(DEVICE["Q"]), "--rate-rad-s", str(DEVICE["rate_rad_s"])] + extra
    rt_cmd = [gyro_rt, "--config", config, "--set", "loop.link=frontend",
              "--set", "loop.mode=lockstep", "--set", "bus.transport=udp",
              "--set", "bus.udp_ports=[%d,%d]" % (rt_port, fe_port),
              "--set", "runner.node=0", "--start",
              "--json", os.path.join(out_dir, "rt.json")]
    fe_log_path = os.path.join(out_dir, "frontend.log")
    fe_proc, fe_log = start(fe_cmd, fe_log_path)
    # The runner's first settings go out at once and only on change: the board must be
    # on the bus first (UDP drops frames for a port nobody has bound yet).
    ready_by = time.monotonic() + 30
    while "listening" not in open(fe_log_path).read() and fe_proc.poll() is None \
            and time.monotonic() < ready_by:
        time.sleep(0.05)
    rt_proc, rt_log = start(rt_cmd, os.path.join(out_dir, "gyro-rt.log"))
    codes = wait_all({"gyro-rt": rt_proc, "frontend": fe_proc}, 270)
    fe_log.close()
    rt_log.close()
    return codes, fe_json, os.path.join(out_dir, "gyro-rt.log"), rt_cmd


def main(argv):
    if len(argv) < 3:
        print("usage: run_gyro_rt_frontend.py GYRO_RT CONFIG OUT_DIR [--operate-s S]")
        return 2
    operate_s = float(argv[argv.index("--operate-s") + 1]) if "--operate-s" in argv else 0.15
    drop = ["--drop-segment", argv[argv.index("--drop-segment") + 1]] \
        if "--drop-segment" in argv else []
    codes, fe_json, rt_log, rt_cmd = run(argv[0], argv[1], argv[2], operate_s, drop)
    failures = []
    print("gyro-rt: %s" % " ".join(rt_cmd))
    rt_text = open(rt_log).read()
    print("--- gyro-rt output (last lines)\n" + "\n".join(rt_text.splitlines()[-15:]))
    for name, code in codes.items():
        if code != 0:
            failures.append("%s exit %s" % (name, code))
    if not rt_text.strip():
        failures.append("gyro-rt printed nothing")
    if not os.path.exists(fe_json):
        failures.append("no front-end summary")
        print("frontend_gyro_rt: FAIL: " + "; ".join(failures))
        return 1
    summary = json.load(open(fe_json))
    states = check_states(summary, os.path.join(argv[2], "rt.json"), failures)
    ident, residual = check_params(summary, failures)
    angle = check_angle(summary, failures)
    if drop and (summary["counters"]["segments_dropped"] != 1
                 or summary["counters"]["blocks_resent"] < 1):
        failures.append("a lost segment was not asked for again (counters %s)"
                        % summary["counters"])
    print("states %s; params %s; residual %s; angle (worst, turned, rate, window) %s; "
          "refused %d; re-sends %d; blocks sent %d, re-sent %d"
          % (states, ident, residual, angle, summary["counters"]["refused"],
             summary["resends"], summary["counters"]["blocks_sent"],
             summary["counters"]["blocks_resent"]))
    if failures:
        print("frontend_gyro_rt: FAIL: " + "; ".join(failures))
        return 1
    print("frontend_gyro_rt: PASS (h %.3g %% off, alpha %.3g deg off, residual %.2g, angle "
          "within %.3g rad over %.3g rad, exit codes gyro-rt %s, frontend %s)"
          % (100 * (ident[0] / summary["device"]["h_N_per_m"] - 1), ident[1], residual,
             angle[0], angle[1], codes["gyro-rt"], codes["frontend"]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

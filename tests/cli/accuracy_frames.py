#!/usr/bin/env python3
"""gyro-hil accuracy --frames: the CSV carries what the comparison used.

Runs a short front-end accuracy run with --frames and --json, then recomputes
max |phi - (truth - truth at the reference)| after 10 ms from the CSV's rows alone and
checks it against the report's max_truth_err_deg; every AngleRate row must have the
telemetry row of its tick.  Usage: accuracy_frames.py GYRO_HIL OUT_DIR
"""
import csv
import json
import math
import os
import subprocess
import sys


def main():
    exe, out = sys.argv[1], sys.argv[2]
    os.makedirs(out, exist_ok=True)
    frames, report = os.path.join(out, "frames.csv"), os.path.join(out, "accuracy.json")
    subprocess.run([exe, "accuracy", "--skip-sample", "--drift-s", "0", "--operate-s", "0.1", "--perturb-h-rel", "0",
                    "--max-truth-err-deg", "10", "--frames", frames, "--json", report, "--out", out],
                   check=True, stdout=subprocess.DEVNULL)
    fe = json.load(open(report))["frontend"]
    rows = list(csv.DictReader(open(frames)))
    tel = {int(r["tick"]): r for r in rows if r["kind"] == "T"}
    ang = [r for r in rows if r["kind"] == "A"]
    if not ang:
        sys.exit("no AngleRate rows")
    missing = [r["tick"] for r in ang if int(r["tick"]) not in tel]
    if missing:
        sys.exit(f"AngleRate rows without their telemetry: {missing[:5]}")
    t0 = fe["operate_start_device_s"]
    # A stamped AngleRate (age_s > 0) carries the truth at its own instant in its row; a
    # predicted one is compared with the truth at its tick's end, in the telemetry's row.
    def truth_of(r):
        return float(r["truth_rad"]) if float(r["age_s"]) > 0 else float(tel[int(r["tick"])]["truth_rad"])
    ref = min(ang, key=lambda r: abs(float(r["device_s"]) - t0))
    truth0 = truth_of(ref)
    worst = 0.0
    for r in ang:
        t = float(r["device_s"]) - t0
        if t < 10e-3 - 1e-9 or t > fe["end_device_s"] - t0 + 1e-9:
            continue
        err = math.degrees(float(r["phi_rad"]) - (truth_of(r) - truth0))
        worst = max(worst, abs(err))
    print(f"max |phi - truth| from the CSV {worst:.6f} deg, report {fe['max_truth_err_deg']:.6f} deg")
    if not abs(worst - fe["max_truth_err_deg"]) < 1e-5:
        sys.exit("the CSV does not reproduce the report's max |phi - truth|")


if __name__ == "__main__":
    main()

#!/usr/bin/python3
"""gyro-hil accuracy over read-out noise seeds 1..N (front-end mode, the issue's profile
and 1 % step), both ways the runner can give its angle (runner.angle_predict):
  - stamped (the default): phi at the instant its telemetry describes, compared with the
    truth there.  Every seed must meet both targets: 0.1 % at 1 s and 0.2 deg on every
    frame after 10 ms.
  - predicted to the tick's end: every seed must meet the angle target and stay under a
    regression bound on max |phi - truth|; the table says how many meet 0.2 deg (the
    others miss it within 3 ticks of the step: docs/results.md).

usage: accuracy_seeds.py GYRO_HIL OUT_DIR [SEEDS]
"""
import json
import os
import subprocess
import sys

ANGLE_PCT = 0.1        # the target, on every seed, both ways
TARGET_DEG = 0.2       # the target, on every seed, stamped
PREDICTED_BOUND_DEG = 0.24  # predicted: a regression bound (the worst of seeds 1-16 is 0.215 deg)


def main():
    if len(sys.argv) < 3:
        print(__doc__)
        return 2
    exe, out = sys.argv[1], sys.argv[2]
    seeds = int(sys.argv[3]) if len(sys.argv) > 3 else 16
    os.makedirs(out, exist_ok=True)
    failures = []
    for mode, sets in (("stamped", []), ("predicted", ["--set", "runner.angle_predict=true"])):
        meet = 0
        print("%s: seed  angle error (%%)  max |phi - truth| (deg)  at (s)" % mode)
        for s in range(1, seeds + 1):
            js = os.path.join(out, "%s%d.json" % (mode, s))
            if os.path.exists(js):
                os.remove(js)
            try:
                p = subprocess.run([exe, "accuracy", "--skip-sample", "--drift-s", "0", "--set", "emulator.seed=%d" % s]
                                   + sets + ["--json", js], capture_output=True, text=True, timeout=120)
            except subprocess.TimeoutExpired:
                failures.append("%s seed %d: timed out" % (mode, s))
                continue
            # 0: both targets met, 1: a target missed; anything else is a crash or bad usage.
            if p.returncode not in (0, 1) or not os.path.exists(js):
                failures.append("%s seed %d: exit %d, %s" % (mode, s, p.returncode, p.stderr.strip()[-300:]))
                continue
            fe = json.load(open(js))["frontend"]
            if not fe["operated"] or fe["fault"] != "none":
                failures.append("%s seed %d: did not operate to the end (%s)" % (mode, s, fe["fault"]))
                continue
            a, m, at = abs(fe["angle_err_pct"]), fe["max_truth_err_deg"], fe["max_truth_err_at_s"]
            print("%9s %4d  %15.4f  %23.4f  %6.3f" % ("", s, a, m, at))
            if p.returncode == 0:
                meet += 1
            if a > ANGLE_PCT:
                failures.append("%s seed %d: angle error %.4f %% > %.1f %%" % (mode, s, a, ANGLE_PCT))
            bound = TARGET_DEG if mode == "stamped" else PREDICTED_BOUND_DEG
            if m > bound:
                failures.append("%s seed %d: max |phi - truth| %.4f deg > %.2f deg" % (mode, s, m, bound))
        print("%s: %d of %d seeds meet both targets (%.1f %%, %.1f deg)" % (mode, meet, seeds, ANGLE_PCT, TARGET_DEG))
    for f in failures:
        print("FAIL " + f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

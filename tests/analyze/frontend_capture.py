#!/usr/bin/python3
"""A front-end capture saved by the diagnostics, analysed as it is (issue: records from
the front-end mode).

The vcan tier's capture_save check (tests/vcan/capture-save.sh) has the emulated board,
with a 3 nm / -2 nm read-out offset, capture a ring-down and tools/diag/capture.sh save
it through the kernel's CAN_ISOTP as CSV: unit-suffixed columns (t_s, x_m, y_m) and the
record's header as '# key=value' lines.  This runs gyro-analyze on that file, untouched,
with the configuration it was taken with, and checks:
  - exit 0, and the report notes the board's zero (so an offset is not in the record);
  - no cause: the board subtracted its zero, so the offset is not left to be named, and
    nothing else is named in its place (no offset-induced false cause);
  - nothing is left unexplained above the noise.
Skips (exit 77) when there is no record: the vcan tier did not run.
    frontend_capture.py BUILD VCAN_OUTDIR OUT"""
import json
import os
import subprocess
import sys


def main():
    build, vcan_out, out = sys.argv[1:4]
    rec = os.path.join(vcan_out, "capture-analyze", "record.csv")
    cfg = os.path.join(vcan_out, "capture-analyze", "capture.toml")
    if not (os.path.exists(rec) and os.path.exists(cfg)):
        print("SKIP: no capture record at %s (the vcan tier's capture_save did not run)" % rec)
        sys.exit(77)
    os.makedirs(out, exist_ok=True)
    res = os.path.join(out, "analysis.json")
    p = subprocess.run([os.path.join(build, "bin", "gyro-analyze"), "discrepancy", rec, "--config", cfg, "--json", res,
                        "--plots", os.path.join(out, "plots"), "--quiet"],
                       capture_output=True, text=True, timeout=240)
    sys.stdout.write(p.stdout)
    if p.returncode != 0:
        sys.stdout.write(p.stderr)
        sys.exit("FAIL: gyro-analyze exit %d" % p.returncode)
    j = json.load(open(res))
    u = j["unexplained"]
    fails = []
    if "the front end subtracted its zero" not in p.stdout:
        fails.append("the report does not note the board's zero")
    if j["causes"]:
        fails.append("causes %s on a zeroed capture of the paper's device" % j["causes"])
    if u["significant"] is not False:
        fails.append("unexplained excess: " + u["note"])
    print("capture: %d samples at %.0f Hz; causes %s; %s" %
          (j["record"]["samples"], j["record"]["fs_Hz"], j["causes"] or "none", u["note"]))
    if fails:
        sys.exit("FAIL: " + "; ".join(fails))
    print("PASS")


if __name__ == "__main__":
    main()

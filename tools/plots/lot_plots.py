#!/usr/bin/python3
"""PNG plots of a lot study (`gyro-sim lot --out DIR`, or `gyro-sim lot-summary`):
  lot_yield.png           yield against the angle-error spec threshold (the spec marked),
                          with its 95 % Wilson interval
  lot_histograms.png      the drawn mismatch, the identification error, the residual
                          mismatch after the trim, the angle error and the largest voltage
  lot_failing_region.png  every device in the (h, alpha) plane, coloured by what it failed
    lot_plots.py DIR      (reads DIR/devices.csv and DIR/summary.json)"""
import csv
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLOURS = {"pass": "C2", "unphysical": "0.6", "identification failed": "C4", "trim refused": "C3",
           "out of voltage range": "C1", "verification failed": "C0", "angle error": "C5"}


def wilson(k, n, z=1.959963984540054):
    if n == 0:
        return 0.0, 0.0
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, c - h), min(1.0, c + h)


def main(d):
    with open(os.path.join(d, "devices.csv")) as f:
        rows = list(csv.DictReader(f))
    s = json.load(open(os.path.join(d, "summary.json")))
    n = len(rows)
    num = lambda r, k: float(r[k])  # noqa: E731
    name = s["lot"]["name"]
    spec = s["spec"]

    # Yield against the angle-error threshold: a device that reached OPERATE passes at a
    # threshold x when its angle error is at most x; the others fail at every threshold.
    reached = np.array([num(r, "angle_error_rel") for r in rows if r["reason"] in ("pass", "angle error")])
    xs = np.logspace(-4, -1, 200)
    ys = np.array([np.sum(reached <= x) / n for x in xs])
    lo_hi = np.array([wilson(int(np.sum(reached <= x)), n) for x in xs])
    fig, ax = plt.subplots(figsize=(8, 5))
    ax.semilogx(xs * 100, ys * 100, "C0", lw=1.8, label="yield")
    ax.fill_between(xs * 100, lo_hi[:, 0] * 100, lo_hi[:, 1] * 100, color="C0", alpha=0.2, label="95 % interval")
    ax.axvline(spec["angle_error_max_rel"] * 100, color="k", ls="--", lw=1,
               label="spec %.3g %%: yield %.1f %%" % (spec["angle_error_max_rel"] * 100, s["yield"] * 100))
    ax.set_xlabel("angle error threshold, Fig. 11 (f) (% of the angle)")
    ax.set_ylabel("yield (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("%s: %d devices; trim and verification as the runner does them" % (name, n), fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "lot_yield.png"), dpi=110)
    plt.close(fig)

    # Histograms.
    fig, ax = plt.subplots(2, 3, figsize=(14, 7.5))
    ax = ax.ravel()
    h = np.array([num(r, "h_rel") for r in rows]) * 100
    ax[0].hist(h, bins=30, color="C0")
    ax[0].set_xlabel("drawn h / kn (%)")
    idr = [(num(r, "id_h_rel") - num(r, "h_rel")) * 100 for r in rows if not math.isnan(num(r, "id_h_rel"))]
    ax[1].hist(idr, bins=30, color="C4")
    ax[1].set_xlabel("identified - drawn h / kn (%)")
    def hist_with_limit(a, key, log, colour, limit, label):
        """A histogram of one column (log10 where asked) with the spec's limit marked."""
        v = np.array([num(r, key) for r in rows if not math.isnan(num(r, key))])
        if not len(v):
            return
        a.hist(np.log10(np.maximum(v, 1e-9)) if log else v, bins=30, color=colour)
        a.axvline(math.log10(limit) if log else limit, color="k", ls="--", lw=1, label=label)
        a.legend(fontsize=8)

    hist_with_limit(ax[2], "residual_h_rel", True, "C0", spec["residual_h_max_rel"], "spec")
    ax[2].set_xlabel("log10 residual h / kn after the trim")
    hist_with_limit(ax[3], "angle_error_rel", True, "C5", spec["angle_error_max_rel"], "spec")
    ax[3].set_xlabel("log10 angle error (relative)")
    hist_with_limit(ax[4], "v_max", False, "C1", spec["voltage_limit_V"], "limit")
    ax[4].set_xlabel("largest electrode voltage of the trim (V)")
    for a in ax[:5]:
        a.set_ylabel("devices")
        a.grid(alpha=0.3)
    ax[5].axis("off")
    lines = ["%s: %d devices" % (name, n), "yield %.2f %% (95 %%: %.2f .. %.2f %%)" %
             (100 * s["yield"], 100 * s["yield_ci95"][0], 100 * s["yield_ci95"][1]), ""]
    lines += ["%-22s %d" % (k, v) for k, v in s["failures"].items()]
    ax[5].text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "lot_histograms.png"), dpi=110)
    plt.close(fig)

    # The failing region in the (h, alpha) plane.
    fig, ax = plt.subplots(figsize=(8, 6))
    for reason, c in COLOURS.items():
        pts = [(num(r, "h_rel") * 100, num(r, "alpha_deg")) for r in rows if r["reason"] == reason]
        if pts:
            p = np.array(pts)
            ax.scatter(p[:, 0], p[:, 1], s=10, color=c, label="%s (%d)" % (reason, len(pts)))
    ax.set_xlabel("drawn h / kn (%)")
    ax.set_ylabel("drawn alpha (deg)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title("%s: what each device failed" % name, fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "lot_failing_region.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: lot_plots.py DIR")
    main(sys.argv[1])

#!/usr/bin/python3
"""Plots for `gyro-sim paper --plots DIR`: Fig. 8 (Lissajous figure and spectra) and the six
panels of Fig. 11, from the CSV files gyro-sim writes into DIR."""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def load(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def fig8(d: Path, report):
    rec = load(d / "record.csv")
    sp = load(d / "spectra.csv")
    a_deg = report["identification"]["precise"]["alpha_deg"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    first = rec["t_s"] <= 2e-3  # the first 2 ms: the rectangle fills in over the record
    ax1.plot(rec["x_m"][first] * 1e6, rec["y_m"][first] * 1e6, lw=0.4, color="tab:blue")
    r = 1.1 * np.max(np.hypot(rec["x_m"], rec["y_m"])) * 1e6
    for ang, lab in ((a_deg, r"$\bar X$"), (a_deg + 90, r"$\bar Y$")):
        c, s = np.cos(np.radians(ang)), np.sin(np.radians(ang))
        ax1.plot([-r * c, r * c], [-r * s, r * s], "k--", lw=1)
        ax1.text(r * c, r * s, lab)
    ax1.set_aspect("equal")
    ax1.set_xlabel("x (µm)")
    ax1.set_ylabel("y (µm)")
    ax1.set_title(f"Fig. 8(a): Lissajous figure, principal axes from PCA (α = {a_deg:.3f}°)")
    band = (sp["f_Hz"] > 7000) & (sp["f_Hz"] < 13000)
    f = sp["f_Hz"][band] / 1e3
    ax2.plot(f, sp["X"][band] / sp["X"][band].max(), "k-", label="X (two peaks, eqs. 22-23)")
    ax2.plot(f, sp["Q1"][band] / sp["Q1"][band].max(), "tab:red", lw=1, label=r"$q_1$ (eq. 24)")
    ax2.plot(f, sp["Q2"][band] / sp["Q2"][band].max(), "tab:green", lw=1, label=r"$q_2$ (eq. 24)")
    ax2.set_yscale("log")
    ax2.set_xlabel("frequency (kHz)")
    ax2.set_ylabel("normalised |FFT|")
    p = report["identification"]["paper"]
    q = report["identification"]["precise"]
    ax2.set_title(
        f"Fig. 8(b): spectra. paper: h/kn = {p['h_rel_pct']:.2f} %, α = {p['alpha_deg']:.2f}°;"
        f" precise: {q['h_rel_pct']:.4f} %, {q['alpha_deg']:.4f}°", fontsize=9)
    ax2.legend()
    fig.tight_layout()
    fig.savefig(d / "fig8_lissajous_spectra.png", dpi=110)
    plt.close(fig)


TITLES = {
    "a": "(a) no imperfection",
    "b": "(b) 10 %/10°, uncompensated",
    "c": "(c) feedback only",
    "d": "(d) feedforward only",
    "e": "(e) feedforward + 1 % in-run",
    "f": "(f) dual stage + 1 % in-run",
}


def fig11(d: Path, report):
    fig, axes = plt.subplots(3, 4, figsize=(16, 12),
                             gridspec_kw={"width_ratios": [1, 1.4, 1, 1.4]})
    for i, c in enumerate("abcdef"):
        tr = load(d / f"fig11_{c}.csv")
        row, col = divmod(i, 2)
        ax_xy, ax_phi = axes[row][2 * col], axes[row][2 * col + 1]
        ax_xy.plot(tr["x_m"] * 1e6, tr["y_m"] * 1e6, lw=0.2)
        ideal = tr["ideal_rad"][-1]
        r = 0.12
        ax_xy.plot([-r * np.cos(ideal), r * np.cos(ideal)], [-r * np.sin(ideal), r * np.sin(ideal)],
                   "k--", lw=1, label="ideal line at 10 ms")
        ax_xy.set_aspect("equal")
        ax_xy.set_xlim(-r, r)
        ax_xy.set_ylim(-r, r)
        ax_xy.set_title(TITLES[c], fontsize=10)
        ax_xy.set_xlabel("x (µm)", fontsize=8)
        ax_phi.plot(tr["t_s"] * 1e3, np.degrees(tr["phi_rad"]), label="φ (eq. 4)")
        ax_phi.plot(tr["t_s"] * 1e3, np.degrees(tr["ideal_rad"]), "k--", label="−∫Ω dt")
        s = report["scenarios"][c]
        ax_phi.set_title(f"φ(10 ms) = {s['phi_end_deg']:.1f}°, ideal {s['ideal_deg']:.1f}°"
                         f" ({s['error_pct']:+.1f} %)", fontsize=9)
        ax_phi.set_xlabel("t (ms)", fontsize=8)
        ax_phi.set_ylabel("angle (deg)", fontsize=8)
        ax_phi.legend(fontsize=7)
    setup = report.get("scenarios_setup", {})
    fig.suptitle(f"Fig. 11 on the device model: Ω = {setup.get('rate_rad_per_s', '?')} rad/s, "
                 f"V_DC = {report['trim']['vdc_opt_V']:.2f} V in every case")
    fig.tight_layout()
    fig.savefig(d / "fig11_cases.png", dpi=100)
    plt.close(fig)


def main():
    if len(sys.argv) != 2:
        print("usage: paper_plots.py DIR", file=sys.stderr)
        return 2
    d = Path(sys.argv[1])
    report = json.loads((d / "report.json").read_text())
    fig8(d, report)
    fig11(d, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

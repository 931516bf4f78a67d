#!/usr/bin/python3
"""Plots for `gyro-hil demo --out DIR`: the identification record, the electrode voltages
through calibrate -> trim -> operate (from the candump log of the bus), and the
precession angle against -int Omega dt."""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "diag"))
import gyroframes as gf  # noqa: E402


def identification(d: Path, runner, report):
    rec = runner.get("identification_record")
    if not rec:
        return
    x = np.array(rec["x_m"]) * 1e6
    y = np.array(rec["y_m"]) * 1e6
    t = np.arange(len(x)) / rec["fs_Hz"] * 1e3
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    a1.plot(t, x, lw=0.6, label="x")
    a1.plot(t, y, lw=0.6, label="y")
    a1.set_xlabel("t since release (ms)")
    a1.set_ylabel("deflection (µm)")
    a1.legend()
    idn, tru = report.get("identified", {}), report.get("truth", {})
    a1.set_title(f"identification record over the bus ({len(x)} samples at {rec['fs_Hz'] / 1e3:.0f} kHz): "
                 f"h/kn {idn.get('h_rel_pct', float('nan')):.4f} % (truth {tru.get('h_rel_pct', 0):.1f}), "
                 f"α {idn.get('alpha_deg', float('nan')):.3f}° (truth {tru.get('alpha_deg', 0):.1f})", fontsize=9)
    a2.plot(x, y, lw=0.3)
    a2.set_aspect("equal")
    a2.set_xlabel("x (µm)")
    a2.set_ylabel("y (µm)")
    a2.set_title("Lissajous figure", fontsize=9)
    fig.tight_layout()
    fig.savefig(d / "demo_identification.png", dpi=100)
    plt.close(fig)


def voltages(d: Path, report):
    log = d / "bus.log"
    if not log.exists():
        return
    cfg = gf.BusConfig()
    rows, states, t_state = [], [], []
    n_drive = 0
    for line in log.read_text().splitlines():
        parts = line.split()
        if len(parts) < 3:
            continue
        ident, sep, rest = parts[2].partition("#")
        try:
            can_id = int(ident, 16)
        except ValueError:
            continue
        data = bytes.fromhex(rest[2:] if rest.startswith("#") else rest)
        try:
            if can_id == cfg.drive_id:
                dv = gf.decode("DriveVoltages", data, cfg)
                rows.append([dv[k] for k in dv if str(k).startswith("V")])
                n_drive += 1
            elif can_id == cfg.status_id:
                states.append(gf.decode("Status", data, cfg)["state"])
                t_state.append(n_drive)
        except gf.DecodeError:
            continue
    if not rows:
        return
    V = np.array(rows)
    t = np.arange(len(V)) / 200e3 * 1e3  # one drive frame per 5 us control period
    fig, ax = plt.subplots(figsize=(13, 4.5))
    names = ["x1", "x2", "x3", "x4", "y1", "y2", "y3", "y4"]
    for k in range(min(8, V.shape[1])):
        ax.plot(t, V[:, k], lw=0.7, label=names[k])
    last = None
    for s, n in zip(states, t_state):
        if s != last:
            ax.axvline(n / 200e3 * 1e3, color="k", lw=0.5, ls="--")
            ax.text(n / 200e3 * 1e3, ax.get_ylim()[1] if ax.get_ylim()[1] > 0 else 1, f" {s}", fontsize=8, va="top")
            last = s
    tr = report.get("trim", {})
    ax.set_title(f"electrode voltages on the bus: deflect-and-release, then the trim V_DC = {tr.get('vdc_V', 0):.3f} V, "
                 f"v_xx = {tr.get('v_xx_V', 0):.3f} V, v_q = {tr.get('v_q_V', 0):.3f} V, plus feedback", fontsize=9)
    ax.set_xlabel("device time (ms, drive frames x 5 µs)")
    ax.set_ylabel("V")
    ax.legend(ncol=8, fontsize=7)
    fig.tight_layout()
    fig.savefig(d / "demo_voltages.png", dpi=100)
    plt.close(fig)


def angle(d: Path, report):
    p = d / "angle.csv"
    if not p.exists():
        return
    a = np.genfromtxt(p, delimiter=",", names=True)
    if a.size < 2:
        return
    op = report.get("operate", {})
    # phi is measured from the release (start_device_s); the angle frames start a little
    # later, so put the ideal on the same origin: mean rate over OPERATE times the gap.
    t_start = op.get("start_device_s", a["t_s"][0])
    rate = np.radians(op.get("ideal_angle_deg", 0.0)) / max(op.get("duration_s", 1.0), 1e-12)
    ideal = a["ideal_rad"] - a["ideal_rad"][0] + rate * (a["t_s"][0] - t_start)
    t = (a["t_s"] - t_start) * 1e3
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    a1.plot(t, np.degrees(a["phi_rad"]), label="φ from the runner (AngleOutput frames)")
    a1.plot(t, np.degrees(ideal), "k--", label="−∫Ω dt")
    if op.get("perturbation_device_s", -1) > 0:
        tp = (op["perturbation_device_s"] - t_start) * 1e3
        for ax in (a1, a2):
            ax.axvline(tp, color="tab:red", lw=0.8, ls=":")
        a1.text(tp, a1.get_ylim()[1], " +1 % perturbation", color="tab:red", fontsize=8, va="top")
    a1.set_ylabel("angle (deg)")
    a1.legend()
    a1.set_title(f"OPERATE: φ = {op.get('angle_deg', 0):.1f}° against {op.get('ideal_angle_deg', 0):.1f}° "
                 f"({100 * op.get('angle_error_rel', 0):+.3f} %)", fontsize=10)
    a2.plot(t, np.degrees(a["phi_rad"] - ideal))
    a2.set_ylabel("φ − ideal (deg)")
    a2.set_xlabel("time since the release of the pattern (ms)")
    fig.tight_layout()
    fig.savefig(d / "demo_angle.png", dpi=100)
    plt.close(fig)


def main():
    d = Path(sys.argv[1])
    report = json.loads((d / "report.json").read_text())
    runner = json.loads((d / "runner.json").read_text()) if (d / "runner.json").exists() else {}
    identification(d, runner, report)
    voltages(d, report)
    angle(d, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())

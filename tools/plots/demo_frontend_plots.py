#!/usr/bin/python3
"""Plots for `gyro-hil demo --set loop.link=frontend --out DIR`: the identification record
(as the sample-mode demo draws it), the angle phi against DeviceTruth's true pattern angle
and -int Omega dt through OPERATE, and the bus load over OPERATE in 10 ms windows against
gyro-rt's stated worst case."""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from demo_plots import identification  # noqa: E402


def angle(d: Path, report):
    p = d / "angle.csv"
    if not p.exists():
        return
    a = np.genfromtxt(p, delimiter=",", names=True)
    if a.size < 2:
        return
    op = report.get("operate", {})
    t = a["t_s"] * 1e3
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    a1.plot(t, np.degrees(a["phi_rad"]), label="φ from the runner (AngleRate)")
    a1.plot(t, np.degrees(a["true_rad"]), ":", label="true pattern angle (DeviceTruth)")
    a1.plot(t, np.degrees(a["ideal_rad"]), "k--", lw=0.8, label="−∫Ω dt (DeviceTruth)")
    a1.set_ylabel("angle since the reference (deg)")
    a1.legend(fontsize=8)
    a1.set_title(f"front-end OPERATE: φ at the end {op.get('angle_deg', 0):.2f}° against −∫Ω dt "
                 f"{op.get('ideal_angle_deg', 0):.2f}° ({100 * op.get('angle_error_rel', 0):+.3f} %)", fontsize=9)
    a2.plot(t, np.degrees(a["phi_rad"] - a["true_rad"]), lw=0.7, label="φ − true pattern angle")
    a2.plot(t, np.degrees(a["true_rad"] - a["ideal_rad"]), lw=0.7, label="true pattern angle − (−∫Ω dt)")
    tr = op.get("track", {})
    a2.axvline(1e3 * tr.get("after_s", 0.01), color="0.5", lw=0.5)
    a2.set_title(f"max |φ − true| after {1e3 * tr.get('after_s', 0.01):.0f} ms: {tr.get('max_abs_deg', 0):.3f}° "
                 f"(rms {tr.get('rms_deg', 0):.3f}°)", fontsize=9)
    tp = report.get("perturbation_device_s", -1)
    if tp > 0 and "start_device_s" in op:
        for ax in (a1, a2):
            ax.axvline(1e3 * (tp - op["start_device_s"]), color="tab:red", lw=0.8, ls=":")
        a2.text(1e3 * (tp - op["start_device_s"]), a2.get_ylim()[1], " perturbation", color="tab:red",
                fontsize=8, va="top")
    a2.set_xlabel("device time since the reference of φ (ms)")
    a2.set_ylabel("deg")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(d / "demo_fe_angle.png", dpi=100)
    plt.close(fig)


def load(d: Path, report):
    p = d / "busload-device.json"
    if not p.exists():
        return
    b = json.loads(p.read_text())
    L = report.get("bus_load", {})
    rows = b.get("windows", [])
    if not rows:
        return
    t = np.array([r["t_s"] for r in rows]) - b.get("from_s", 0.0)
    v = np.array([r["load"] for r in rows]) * 100
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.step(t * 1e3, v, where="post", label="busload.py, 10 ms windows (device time)")
    st = L.get("stated", {})
    ax.axhline(100 * st.get("with_truth", 0), color="k", ls="--", lw=0.8, label="gyro-rt's worst case")
    ax.axhline(100 * st.get("without_truth", 0), color="0.4", ls=":", lw=0.8,
               label="gyro-rt's worst case without DeviceTruth")
    c = L.get("counted", {})
    ax.set_title(f"bus load over OPERATE: counted {100 * c.get('with_truth', 0):.2f} % "
                 f"({100 * c.get('without_truth', 0):.2f} % without DeviceTruth), stated "
                 f"{100 * st.get('with_truth', 0):.2f} % ({100 * st.get('without_truth', 0):.2f} %)", fontsize=9)
    ax.set_xlabel("device time since the reference of φ (ms)")
    ax.set_ylabel("load (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(d / "demo_fe_load.png", dpi=100)
    plt.close(fig)


def main():
    d = Path(sys.argv[1])
    report = json.loads((d / "report.json").read_text())
    runner = json.loads((d / "runner.json").read_text()) if (d / "runner.json").exists() else {}
    identification(d, runner, report)
    angle(d, report)
    load(d, report)


if __name__ == "__main__":
    main()

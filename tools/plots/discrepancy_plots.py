#!/usr/bin/python3
"""PNG plots of `gyro-analyze discrepancy --plots DIR`: residuals in time and the
signatures that tell the causes apart (decay envelope, frequency against amplitude and
time, pattern angle, quadrature), for the data and both fitted models; and what the
chosen model leaves unexplained (the residual's spectrum against its noise floor, the
lines found, the residual's envelope).
    discrepancy_plots.py DIR
reads DIR/discrepancy_trace.csv, DIR/discrepancy_signatures.csv,
DIR/discrepancy_residual_spectrum.csv, DIR/discrepancy.json."""
import csv
import json
import os
import sys
from textwrap import wrap

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def fmt(v, scale=1.0):
    """A number of the report (null where the fit diverged) for a title."""
    return "n/a" if v is None else "%.4g" % (v * scale)


def main(d):
    with open(os.path.join(d, "discrepancy.json")) as f:
        rep = json.load(f)
    tr = np.genfromtxt(os.path.join(d, "discrepancy_trace.csv"), delimiter=",", names=True)
    sig = {}
    with open(os.path.join(d, "discrepancy_signatures.csv")) as f:
        for row in csv.DictReader(f):
            s = sig.setdefault(row["which"], {k: [] for k in row if k != "which"})
            for k, v in row.items():
                if k != "which":
                    s[k].append(float(v))
    sig = {k: {kk: np.array(vv) for kk, vv in v.items()} for k, v in sig.items()}
    causes = ", ".join(rep["causes"]) or "none"
    val = rep["validation"]
    t_ms = tr["t_s"] * 1e3
    split_ms = t_ms[tr["train"] > 0][-1] if np.any(tr["train"] > 0) else None

    # Residuals in time.
    fig, ax = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    # Thin a long record for drawing (every point of a 40000-sample record is a smear).
    step = max(1, len(t_ms) // 20000)
    for a, (name, lab) in zip(ax, (("nominal", "paper's model"), ("extended", "extended model: " + causes))):
        for q, c in (("x", "C0"), ("y", "C1")):
            res = (tr[q + "_" + name + "_m"] - tr[q + "_m"]) * 1e9
            a.plot(t_ms[::step], res[::step], c, lw=0.5, label=q + " residual")
        if split_ms is not None:
            a.axvline(split_ms, color="k", ls="--", lw=1)
            a.text(split_ms, a.get_ylim()[1] * 0.9, "  held-out ->", fontsize=8)
        a.set_ylabel("model - data (nm)")
        a.set_title(lab, fontsize=10)
        a.legend(loc="upper left", fontsize=8)
        a.grid(alpha=0.3)
    ax[-1].set_xlabel("t (ms)")
    fig.suptitle("Residuals: held-out rms %s nm (paper's model) vs %s nm (extended), gain %sx"
                 % (fmt(val["rms_nominal_m"], 1e9), fmt(val["rms_extended_m"], 1e9), fmt(val["gain"])))
    fig.tight_layout()
    fig.savefig(os.path.join(d, "discrepancy_residuals.png"), dpi=110)
    plt.close(fig)

    # Signatures.
    style = {"data": ("k", "o", "data"), "nominal": ("C3", None, "paper's model"),
             "extended": ("C2", None, "extended: " + causes)}
    fig, ax = plt.subplots(2, 3, figsize=(14, 7.5))
    ax = ax.ravel()
    for name, (c, m, lab) in style.items():
        if name not in sig:
            continue
        s = sig[name]
        kw = dict(color=c, label=lab)
        if m:
            kw.update(marker=m, ms=2.5, ls="none")
        else:
            kw.update(lw=1.4)
        t = s["t_s"] * 1e3
        ax[0].semilogy(t, s["amplitude_m"] * 1e9, **kw)
        ax[1].plot((s["amplitude_m"] * 1e6) ** 2, s["freq_Hz"], **kw)
        ax[2].plot(t, s["freq_Hz"], **kw)
        ax[3].plot(t, np.degrees(s["phi_rad"]), **kw)
        ax[4].plot(t, s["quadrature_m"] * 1e9, **kw)
    if "data" in sig:  # the data's envelope against one exponential
        s = sig["data"]
        c1 = np.polyfit(s["t_s"], np.log(s["amplitude_m"]), 1)
        ax[0].semilogy(s["t_s"] * 1e3, np.exp(np.polyval(c1, s["t_s"])) * 1e9, "k:", lw=1, label="one exponential")
    titles = ["decay envelope sqrt(a^2+b^2)", "frequency against amplitude^2", "frequency against time",
              "pattern angle", "quadrature (semi-minor axis b)"]
    xl = ["t (ms)", "A^2 (um^2)", "t (ms)", "t (ms)", "t (ms)"]
    yl = ["amplitude (nm)", "f (Hz)", "f (Hz)", "phi (deg)", "b (nm)"]
    for a, ti, x, y in zip(ax, titles, xl, yl):
        a.set_title(ti, fontsize=10)
        a.set_xlabel(x)
        a.set_ylabel(y)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[5].axis("off")
    lines = ["causes: " + causes, ""]
    for k, v in rep["parameters"].items():
        if v is not None:
            lines.append("%-14s %.6g" % (k, v))
    lines += ["", "BIC (training): %s -> %s" % (fmt(val["criterion"]["nominal"]), fmt(val["criterion"]["extended"])),
              "held-out gain: %sx" % fmt(val["gain"])]
    ax[5].text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=9)
    fig.suptitle("What the paper's model gets wrong: signatures of %s" % os.path.basename(rep["record"]["file"]))
    fig.tight_layout()
    fig.savefig(os.path.join(d, "discrepancy_signatures.png"), dpi=110)
    plt.close(fig)
    unexplained_plot(d, rep)


def unexplained_plot(d, rep):
    """discrepancy_unexplained.png: the residual's spectrum, its floor and lines; its envelope."""
    path = os.path.join(d, "discrepancy_residual_spectrum.csv")
    if not os.path.exists(path):
        return
    sp = np.genfromtxt(path, delimiter=",", names=True)
    u = rep["unexplained"]
    fig, ax = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={"width_ratios": [2, 1]})
    ax[0].semilogy(sp["f_Hz"] / 1e3, np.sqrt(sp["psd_m2_per_Hz"]) * 1e9, "C0", lw=0.6, label="residual (x, y mean)")
    ax[0].semilogy(sp["f_Hz"] / 1e3, np.sqrt(sp["floor_m2_per_Hz"]) * 1e9, "k", lw=1.2, label="noise floor")
    for ln in u["lines"]:
        ax[0].axvline(ln["frequency_Hz"] / 1e3, color="C3", ls=":", lw=1)
        ax[0].text(ln["frequency_Hz"] / 1e3, ax[0].get_ylim()[1] * 0.5, " %.1f Hz\n x %.3g nm\n y %.3g nm" %
                   (ln["frequency_Hz"], ln["amplitude_x_m"] * 1e9, ln["amplitude_y_m"] * 1e9), fontsize=7, va="top",
                   color="C3")
    ax[0].set_xlabel("f (kHz)")
    ax[0].set_ylabel("amplitude spectral density (nm/sqrt(Hz))")
    ax[0].set_title("residual of the chosen model: %s" % ("significant excess" if u["significant"] else
                                                         "no significant excess"), fontsize=10)
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3)
    env = u["envelope"]
    ax[1].plot(np.array(env["t_s"]) * 1e3, np.array(env["rms_m"]) * 1e9, "C0o-", ms=3, label="residual rms")
    ax[1].axhline(u["noise_m"] * 1e9, color="k", lw=1.2, label="noise (from the floor)")
    ax[1].set_xlabel("t (ms)")
    ax[1].set_ylabel("nm")
    ax[1].set_ylim(bottom=0)
    ax[1].set_title("envelope", fontsize=10)
    ax[1].legend(fontsize=8)
    ax[1].grid(alpha=0.3)
    fig.suptitle("\n".join(wrap(u["note"], 150)), fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "discrepancy_unexplained.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: discrepancy_plots.py DIR")
    main(sys.argv[1])

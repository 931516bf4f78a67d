#!/usr/bin/python3
"""Acceptance check of `gyro-sim paper`: runs it with --json and --plots and checks every
figure the issue asks for, reading the JSON independently of the C++ code."""
import json
import subprocess
import sys
from pathlib import Path


def main():
    exe, out = sys.argv[1], Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    report = out / "paper.json"
    subprocess.run([exe, "paper", "--runs", "100", "--json", str(report), "--plots", str(out / "plots")],
                   check=True)
    r = json.loads(report.read_text())
    fails = []

    def check(ok, what):
        print(("ok   " if ok else "FAIL ") + what)
        if not ok:
            fails.append(what)

    idn = r["identification"]
    check(abs(idn["paper"]["h_rel_pct"] - 10.23) <= 0.01, f"paper h/kn {idn['paper']['h_rel_pct']:.4f} ~ 10.23")
    check(abs(idn["paper"]["alpha_deg"] - 10.16) <= 0.01, f"paper alpha {idn['paper']['alpha_deg']:.4f} ~ 10.16")
    check(abs(idn["precise"]["h_rel_pct"] - 10) <= 0.001, f"precise h/kn {idn['precise']['h_rel_pct']:.6f}")
    check(abs(idn["precise"]["alpha_deg"] - 10) <= 0.001, f"precise alpha {idn['precise']['alpha_deg']:.6f}")
    ns = idn["noise_study"]
    check(ns["runs"] >= 100 and ns["noise_m"] == 1e-9, "noise study: >= 100 runs at 1 nm")
    check(ns["rms_error_h_rel_pct"] <= 1.5 * ns["crlb_h_rel_pct"],
          f"h rms {ns['rms_error_h_rel_pct']:.3g} <= 1.5 x CRLB {ns['crlb_h_rel_pct']:.3g}")
    check(ns["rms_error_alpha_deg"] <= 1.5 * ns["crlb_alpha_deg"],
          f"alpha rms {ns['rms_error_alpha_deg']:.3g} <= 1.5 x CRLB {ns['crlb_alpha_deg']:.3g}")
    lq = idn["low_q"]["precise_with_controller"]
    check(lq["rms_error_h_rel_pct"] <= 0.05 and lq["rms_error_alpha_deg"] <= 0.05, f"Q=50 with controller {lq}")
    t = r["trim"]
    check(abs(t["vdc_opt_V"] - 4.20) <= 0.05, f"V_DC {t['vdc_opt_V']:.4f} ~ 4.20")
    check(t["residual_h_rel_pct"] <= 0.01, f"trim residual {t['residual_h_rel_pct']:.5f} % <= 0.01 % at x0 = 0.01 um")
    # At the operating amplitude (the identification record's 0.1 um) the electrodes' cubic
    # terms leave 0.16 %: bounded, and falling as x0^2 (so it is the cubic terms, not the trim).
    op = t["residual_operating_h_rel_pct"]
    check(abs(t["residual_operating_x0_m"] - 0.1e-6) < 1e-12 and op <= 0.2,
          f"trim residual at the operating amplitude {op:.4f} % <= 0.2 %")
    by = {round(a["x0_m"] * 1e9): abs(a["residual_h_rel_pct"]) for a in t["residual_by_amplitude"]}
    ratio = by[100] / by[50]
    check(3.2 <= ratio <= 4.8, f"trim residual falls as x0^2: 0.1 um / 0.05 um = {ratio:.2f} (4 expected)")
    err = {c: abs(s["phi_end_deg"] - s["ideal_deg"]) / abs(s["ideal_deg"]) for c, s in r["scenarios"].items()}
    check(err["a"] <= 0.02, f"(a) {err['a']:.4f} within 2 %")
    check(err["b"] >= 0.5, f"(b) {err['b']:.3f} >= 50 % off")
    check(err["c"] >= 0.2, f"(c) {err['c']:.3f} >= 20 % off")
    check(err["e"] >= 0.2, f"(e) {err['e']:.3f} >= 20 % off")
    check(err["d"] <= 0.05, f"(d) {err['d']:.4f} within 5 %")
    check(err["f"] <= 0.05, f"(f) {err['f']:.4f} within 5 %")
    check(4 * err["f"] <= err["e"], "(f) at least 4x closer than (e)")
    for png in ("fig8_lissajous_spectra.png", "fig11_cases.png"):
        p = out / "plots" / png
        check(p.exists() and p.stat().st_size > 10000 and p.read_bytes()[:4] == b"\x89PNG", f"plot {png}")
    print(f"{len(fails)} failed")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())

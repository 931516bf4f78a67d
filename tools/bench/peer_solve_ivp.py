#!/usr/bin/python3
"""The peer of gyro-bench's BM_Integrate10msOneShot: the Fig. 11 case (d) device integrated
over 10 ms with scipy's solve_ivp (DOP853), written the way a researcher would write it:
a scalar-Python right-hand side (no numpy inside it) implementing the same model as
plant_emulator/src/plant.cpp + electrostatics.cpp:

  eq. (9) in the rotating frame, full kinematics, Omega constant (dOmega/dt = 0):
    a = F/m - 2 Omega J v + Omega^2 q,      J (x, y) = (-y, x)
  F = -K q + F_e(q, V),  K = kn I + h [[cos 2a, sin 2a], [sin 2a, -cos 2a]]
  F_e from the energy W = 1/2 sum_k C_k V_k^2 of the 8 electrodes,
    C = eps0 t (g -/+ N j) / (d -/+ i),  F = dW/dq at constant voltage.
  Undamped (Q = inf), no in-run perturbation: case (d) of the paper's Fig. 11.

Same scaled state and tolerance as gyro::Integrator: z = (x/d, y/d, xdot/(d wn),
ydot/(d wn)), rtol = 1e-11, atol = 1e-13; output at 1 MHz through t_eval.  The case-(d)
trim voltages come from the command line (run-bench.sh takes them from gyro-bench's JSON
context, where solve_optimal_trim computed them).

Prints JSON: {"peer_s": best-of-N wall time of the solve_ivp call, "nfev": ...,
"x_end_m": ..., "y_end_m": ..., ...}.
"""
import argparse
import json
import math
import sys
import time

from scipy.integrate import solve_ivp


def make_rhs(m, kn, h, alpha, g, d, t_el, N, eps0, Omega, V_DC, v_xx, v_yy, v_q):
    # Stiffness matrix (mechanical, eq. 10/11).
    c2, s2 = math.cos(2 * alpha), math.sin(2 * alpha)
    k11, k12, k22 = kn + h * c2, h * s2, kn - h * c2
    # Electrode voltages (docs/design.md §3 table), feedforward only: v_x = v_y = 0.
    A, B = V_DC + v_xx, V_DC + v_yy
    Vx = (A + v_q, A - v_q, A - v_q, A + v_q)
    Vy = (B + v_q, B - v_q, B - v_q, B + v_q)
    a1, a2, a3, a4 = (v * v for v in Vx)
    b1, b2, b3, b4 = (v * v for v in Vy)
    e = eps0 * t_el
    wn = math.sqrt(kn / m)
    L, Vs = d, d * wn  # state scaling
    W, W2 = Omega, Omega * Omega

    def rhs(t, z):
        zx, zy, zu, zv = z.tolist()
        x, y, vx, vy = zx * L, zy * L, zu * Vs, zv * Vs
        imx, ipx = 1.0 / (d - x), 1.0 / (d + x)
        imy, ipy = 1.0 / (d - y), 1.0 / (d + y)
        Fex = ((g - N * y) * imx * imx * a1 + (g + N * y) * imx * imx * a2
               - (g - N * y) * ipx * ipx * a3 - (g + N * y) * ipx * ipx * a4
               + N * (-imy * b1 + imy * b2 - ipy * b3 + ipy * b4))
        Fey = ((g - N * x) * imy * imy * b1 + (g + N * x) * imy * imy * b2
               - (g - N * x) * ipy * ipy * b3 - (g + N * x) * ipy * ipy * b4
               + N * (-imx * a1 + imx * a2 - ipx * a3 + ipx * a4))
        Fx = -(k11 * x + k12 * y) + 0.5 * e * Fex
        Fy = -(k12 * x + k22 * y) + 0.5 * e * Fey
        ax = Fx / m + 2.0 * W * vy + W2 * x
        ay = Fy / m - 2.0 * W * vx + W2 * y
        return [vx / L, vy / L, ax / Vs, ay / Vs]

    return rhs, L, Vs


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vdc", type=float, required=True, help="V_DC (V)")
    ap.add_argument("--vxx", type=float, required=True, help="v_xx (V)")
    ap.add_argument("--vyy", type=float, required=True, help="v_yy (V)")
    ap.add_argument("--vq", type=float, required=True, help="v_q (V)")
    ap.add_argument("--rate", type=float, default=300.0, help="Omega (rad/s)")
    ap.add_argument("--T", type=float, default=10e-3, help="duration (s)")
    ap.add_argument("--fs", type=float, default=1e6, help="output rate (Hz)")
    ap.add_argument("--repeat", type=int, default=3, help="best of N")
    ap.add_argument("--rtol", type=float, default=1e-11)
    ap.add_argument("--atol", type=float, default=1e-13)
    a = ap.parse_args()

    # The paper's device, as plant_emulator/include/gyro/device.hpp defaults it.
    m, kn = 4.10e-10, 1.55
    h, alpha = 0.10 * kn, math.radians(10.0)
    g, d, t_el, N, eps0 = 1200e-6, 2e-6, 2e-6, 52.0, 8.854e-12
    x0 = 0.1e-6

    rhs, L, Vs = make_rhs(m, kn, h, alpha, g, d, t_el, N, eps0, a.rate, a.vdc, a.vxx, a.vyy, a.vq)
    n = int(round(a.T * a.fs)) + 1
    t_eval = [k * (a.T / (n - 1)) for k in range(n)]
    t_eval[-1] = a.T
    z0 = [x0 / L, 0.0, 0.0, 0.0]

    times, sol = [], None
    for i in range(a.repeat):
        t0 = time.perf_counter()
        sol = solve_ivp(rhs, (0.0, a.T), z0, method="DOP853", t_eval=t_eval,
                        rtol=a.rtol, atol=a.atol)
        times.append(time.perf_counter() - t0)
        print(f"peer: run {i + 1}/{a.repeat}: {times[-1]:.3f} s, nfev {sol.nfev}",
              file=sys.stderr)
    if not sol.success:
        print(f"peer: solve_ivp failed: {sol.message}", file=sys.stderr)
        return 1
    z = sol.y[:, -1]
    print(json.dumps({
        "peer_s": min(times),
        "runs_s": times,
        "nfev": int(sol.nfev),
        "outputs": len(sol.t),
        "t_end_s": float(sol.t[-1]),
        "x_end_m": float(z[0] * L),
        "y_end_m": float(z[1] * L),
        "xdot_end_m_per_s": float(z[2] * Vs),
        "ydot_end_m_per_s": float(z[3] * Vs),
        "method": "DOP853", "rtol": a.rtol, "atol": a.atol,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())

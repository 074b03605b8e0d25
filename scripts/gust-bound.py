#!/usr/bin/env python3
"""The least position error any controller can hold a gust to on this vehicle.

The gust fault (`--faults gust`) is a step of lateral acceleration, 2 m/s^2 for 1 s. Against it
the vehicle has only its tilt, and its tilt only through the chain the paper models: the armature
voltage drives the motor (17) with a lag of 76 ms at hover, the motor drives the propeller (14)
with a lag of 172 ms, and the propellers' thrust difference (13) turns the body. This script
linearizes that chain about hover for one axis (a pair of opposite rotors, their voltages moved
by +-du, du within the headroom the dead zone and the saturation (18)-(19) leave at hover):

    d(dwe)/dt = -a_e dwe + g5 du             motor, (17) linearized
    d(dw)/dt  =  b_p dwe - a_p dw            propeller, (14)-(16) linearized
    d(q)/dt   =  4 l b w_h dw / J_y          pitch, (11)-(13)
    d(theta)/dt = q,  d(v)/dt = g theta + d(t),  d(x)/dt = v

and solves, as a linear programme (scipy's HiGHS), for the voltages that keep the largest |x|
smallest when the controller knows the whole gust from `delay` seconds after its onset
(a controller cannot act on a gust before it starts, and a real one learns of it later still).
No controller of this vehicle, linear or not, can do better than that figure to the model's
first order, for a gust along a body axis (one along a diagonal loads both pairs by 1/sqrt(2)
and is easier). With `--speed-bounds` the motor and propeller speeds must also stay within the
bounds Proposition 1 gives the BCTTC (`w_max`).

Reads the vehicle from `firmware-sim params --json` (the consistent model unless FILE is
given). Needs numpy and scipy (`pip install numpy scipy`).

    python3 scripts/gust-bound.py [--params FILE] [--speed-bounds]
"""
import argparse
import json
import subprocess
import sys

try:
    import numpy as np
    from scipy.linalg import expm
    from scipy.optimize import linprog
except ImportError:
    sys.exit("gust-bound.py needs numpy and scipy: pip install numpy scipy")

DT = 0.005  # s, the programme's step: one voltage every 5 ms
HORIZON = 2.0  # s: the peak of a step's error comes within its first 0.3 s


def vehicle(params_file):
    cmd = ["cargo", "run", "--release", "-q", "-p", "firmware-sim", "--", "params", "--json"]
    if params_file:
        cmd.insert(-1, params_file)
    return json.loads(subprocess.check_output(cmd))


def chain(p):
    """The linearized axis: A, B (voltage), E (acceleration disturbance), the voltage headroom."""
    jeq = p["Jr"] * p["r"] ** 2 + p["Jm"] * p["eta"]
    wh, weh, uh = p["hover_w"], p["hover_we"], p["hover_voltage"]
    a_e = (p["Cm"] * p["Ce"] * p["eta"] / p["Ra"] + 2 * p["n"] * p["r"] * weh) / jeq
    g5 = p["Cm"] / (p["Ra"] * jeq)
    a_p = (2 * p["k"] * wh + p["c"]) / p["Ir"]
    b_p = 2 * p["n"] * p["r"] * weh / p["eta"] / p["Ir"]
    k_t = 4 * p["l"] * p["b"] * wh / p["Jy"]
    a = np.zeros((6, 6))
    a[0, 0], a[1, 0], a[1, 1], a[2, 1] = -a_e, b_p, -a_p, k_t
    a[3, 2], a[4, 3], a[5, 4] = 1.0, p["g"], 1.0
    b = np.zeros(6)
    b[0] = g5
    e = np.zeros(6)
    e[4] = 1.0
    headroom = min(p["u5_max"] - uh, uh - p["u5_dead"])
    return a, b, e, headroom, (1 / a_e, 1 / a_p)


def discrete(a, col):
    m = np.zeros((7, 7))
    m[:6, :6], m[:6, 6] = a, col
    md = expm(m * DT)
    return md[:6, :6], md[:6, 6]


def least_peak(p, amplitude, duration, delay, speed_bounds):
    a, b, e, headroom, _ = chain(p)
    ad, bd = discrete(a, b)
    _, ed = discrete(a, e)
    n = int(round(HORIZON / DT))
    d = np.where(np.arange(n) * DT < duration, amplitude, 0.0)
    powers = [np.eye(6)]
    for _ in range(n):
        powers.append(ad @ powers[-1])
    # The state at step k+1 as a linear function of the voltages u_0..u_k and the gust.
    s_u = np.zeros((6, n, n))
    s_d = np.zeros((6, n))
    for k in range(n):
        for j in range(k + 1):
            s_u[:, k, j] = powers[k - j] @ bd
            s_d[:, k] += (powers[k - j] @ ed) * d[j]
    ones = np.ones((n, 1))
    rows = [np.hstack([s_u[5], -ones]), np.hstack([-s_u[5], -ones])]
    rhs = [-s_d[5], s_d[5]]
    if speed_bounds:
        cap = min(p["we_max"] - p["hover_we"], p["w_max"] - p["hover_w"])
        zero = np.zeros((n, 1))
        for state in (0, 1):
            rows += [np.hstack([s_u[state], zero]), np.hstack([-s_u[state], zero])]
            rhs += [cap - s_d[state], cap + s_d[state]]
    late = int(round(delay / DT))
    bounds = [(0.0, 0.0)] * late + [(-headroom, headroom)] * (n - late) + [(0.0, None)]
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), bounds=bounds,
                  method="highs")
    if res.status != 0:
        sys.exit(f"gust-bound.py: the programme did not solve ({res.message})")
    return res.fun


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", help="a parameter file, as firmware-sim params takes")
    ap.add_argument("--speed-bounds", action="store_true",
                    help="keep the motor and propeller speeds within w_max too")
    args = ap.parse_args()
    p = vehicle(args.params)
    _, _, _, headroom, (tau_m, tau_p) = chain(p)
    print(f"vehicle {p['params_name']}: motor lag {tau_m * 1e3:.1f} ms, propeller lag "
          f"{tau_p * 1e3:.1f} ms, voltage headroom +-{headroom:.2f} V at hover"
          + (", speeds within w_max" if args.speed_bounds else ""))
    print("| gust | known after its onset | least largest error |")
    print("|---|---|---|")
    for amplitude, delay in [(2.0, 0.0), (2.0, 0.02), (2.0, 0.05), (2.0, 0.1), (2.0, 0.2),
                             (4.0, 0.0)]:
        peak = least_peak(p, amplitude, 1.0, delay, args.speed_bounds)
        print(f"| {amplitude:g} m/s^2 for 1 s | {delay * 1e3:.0f} ms | {peak:.3f} m |")


if __name__ == "__main__":
    main()

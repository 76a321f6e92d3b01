"""Preview of the degraded-aircraft claim on the *linear* F-16 lateral loop (not the nonlinear model).

Usage: schedgen run configs/f16.toml -o /tmp/f16.h5 && python bench/adaptive_lateral_preview.py /tmp/f16.h5

At 10,000 ft / 500 ft/s: the baseline model-following LQR PI (prefilter, K_servo, K_Pxref) on the
linear servo system (30.81) with Lambda = 0.3 I and a matched roll/yaw moment uncertainty
f = Theta_d^T Phi (roll damping loss in aileron-equivalent deg, |beta| p, yaw stiffness loss),
roll-rate doublets, 100 Hz controller: surfaces held over a sample, the law by theta_step
(forward Euler + projection), the adaptive reference model by discrete_reference / reference_step.
Prints the peak and RMS roll-rate error against the ideal closed loop (Lambda = I, f = 0,
baseline) for baseline, mrac and observer, with and without the feed-forward regressor, and the
surface activity.
"""

from __future__ import annotations

import sys

import h5py
import numpy as np

from schedgen.design import adaptive as ad

LOOP = ("beta", "p", "r"), ("aileron", "rudder"), ("p_stab", "beta")
FULL = ["state", "bias", "abs(beta)*p", "feedforward"]
NO_FF = ["state", "bias", "abs(beta)*p"]


def load(path: str):
    with h5py.File(path) as f:
        g = f["design/lateral"]
        i = int(np.flatnonzero(g["altitude"][:] == 10000.0)[0])
        j = int(np.flatnonzero(g["airspeed"][:] == 500.0)[0])
        return {k: g[k][i, j] for k in ("A_p", "B_p", "C_p", "D_p", "K_servo", "K_Pxref", "A_ref", "B_ref", "C_ref", "D_ref")}


def run(d, des, lam, theta_d, adaptive: bool, dt=0.01, T=20.0, spec=None):
    reg = des.regressor
    A, B, Bc, K = des.A[0], des.B[0], des.B_c[0], des.K_servo[0]
    n, m = A.shape[0], B.shape[1]
    Lam = np.diag(lam)
    Ad_r, Bd_r = ad.reference_zoh(d["A_ref"][None], d["B_ref"][None], dt)
    ref = ad.discrete_reference(des, dt)
    coeff = ad.law_coefficients(spec) if spec else {}
    x, xr, xm = np.zeros(n), np.zeros(2), np.zeros(n)
    th = np.zeros((1, reg.size, m))
    steps = round(T / dt)
    out_p, out_u = np.zeros(steps), np.zeros((steps, m))
    for k in range(steps):
        t = k * dt
        r = np.array([0.3 if (t % 10) < 1 else (-0.3 if (t % 10) < 2 else 0.0), 0.0])  # p_stab doublets
        y_ref = d["C_ref"] @ xr + d["D_ref"] @ r
        u_ff = -d["K_Pxref"] @ xr
        ph = ad.phi(reg, x, u_ff)
        u = -K @ x + u_ff - (ad.augmentation(th, ph[None])[0] if adaptive else 0.0)
        out_p[k], out_u[k] = d["C_p"][0] @ x[2:] + d["D_p"][0] @ u, u  # p_stab
        if adaptive:
            e = x - xm
            th = ad.theta_step(th, e[None], ph[None], des.WB[[0]], des.gamma, dt, theta_max=des.theta_max[[0]],
                               e0=des.e0[[0]], **coeff)
            xm = ad.reference_step(ref, xm[None], x[None], u[None], y_ref[None], u_ff[None])[0]

        def f(xx):
            return A @ xx + B @ Lam @ (u + theta_d.T @ ad.phi(reg, xx, u_ff)) + Bc @ y_ref

        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xr = Ad_r[0] @ xr + Bd_r[0] @ r
    return out_p, out_u


def rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v**2)))


CASES = [
    ("mrac", 0.1, g, FULL) for g in (500.0, 2000.0, 10000.0, 50000.0)
] + [("observer", 0.1, g, FULL) for g in (50.0, 200.0, 1000.0)] + [
    ("mrac", 0.1, 2000.0, NO_FF), ("observer", 0.1, 1000.0, NO_FF),
]


def main(path: str) -> None:
    d = load(path)
    loop = type("Loop", (), {"states": LOOP[0], "inputs": LOOP[1], "outputs": LOOP[2]})
    for mode, nu, gamma, terms in CASES:
        spec = ad.parse_adaptive({"mode": mode, "nu": nu, "gamma": gamma, "lambda_min": 0.25, "uncertainty_bound": 30.0,
                                  "regressor": terms}, "preview", loop)
        des = ad.adaptive_design(*(d[k][None] for k in ("A_p", "B_p", "C_p", "D_p", "K_servo")), spec)
        reg = des.regressor
        theta_d = np.zeros((reg.size, 2))
        idx = reg.slices()
        theta_d[idx["state"][3], 0] = 2.5  # roll damping loss, deg aileron per rad/s of p
        theta_d[idx["abs(beta)*p"][0], 0] = 20.0  # deg per rad rad/s
        theta_d[idx["state"][2], 1] = 20.0  # yaw stiffness loss, deg rudder per rad of beta
        lam = np.array([0.3, 0.3])
        ideal, u_i = run(d, des, np.ones(2), np.zeros_like(theta_d), False)
        base, u_b = run(d, des, lam, theta_d, False)
        adap, u_a = run(d, des, lam, theta_d, True, spec=spec)
        eb, ea = base - ideal, adap - ideal
        rate = np.sqrt(np.mean(np.diff(u_a, axis=0) ** 2, axis=0)) / 0.01
        print(f"{mode:8s} nu={nu:<4g} Gamma={gamma:<7g} {'+'.join(terms):38s} p_stab error vs ideal: peak "
              f"{np.abs(eb).max():.3f} -> {np.abs(ea).max():.3f} rad/s, RMS {rms(eb):.4f} -> {rms(ea):.4f} "
              f"(ratio {rms(ea) / rms(eb):.2f}); peak |u| ideal {np.abs(u_i).max(0).round(1)} baseline "
              f"{np.abs(u_b).max(0).round(1)} adaptive {np.abs(u_a).max(0).round(1)} deg, RMS du/dt {rate.round(1)} deg/s")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "/tmp/f16.h5")

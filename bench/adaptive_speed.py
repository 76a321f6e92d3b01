"""Time schedgen.design.adaptive: the batched design per point, and one step of the adaptive law.

Usage: python bench/adaptive_speed.py [N]
Design: ``adaptive_design`` on N F-16-like lateral servo systems (3 plant states, 2 outputs, 2
inputs: n = 5), baseline gains from scipy's CARE; against a per-point loop of scipy's
``solve_continuous_lyapunov`` + ``solve_continuous_are`` (dual form) doing the same two solves.
Law: ``theta_step`` (projection, dead-zone, e-modification on) for 1 and for N points, the
regressor (state, bias, one |x_i| x_j term: N_phi = 7). Best of 3 (the machine may be shared).
"""

from __future__ import annotations

import sys
import time
from types import SimpleNamespace

import numpy as np
import scipy.linalg

from schedgen.design import adaptive as ad

LOOP = SimpleNamespace(states=("beta", "p", "r"), inputs=("aileron", "rudder"), outputs=("p_stab", "beta"))


def lateral_servo(n: int, seed: int = 0):
    """F-16-like lateral plants (beta, p, r) with +-30 % scatter, and their LQR PI servo gains."""
    rng = np.random.default_rng(seed)
    A0 = np.array([[-0.322, 0.0364, -0.9917], [-30.65, -3.678, 0.6646], [8.54, -0.0254, -0.4764]])
    B0 = np.array([[0.0003, 0.0008], [-0.7333, 0.1315], [-0.0319, -0.062]])
    Ap = A0 * rng.uniform(0.7, 1.3, size=(n, 3, 3))
    Bp = B0 * rng.uniform(0.7, 1.3, size=(n, 3, 2))
    Cp = np.broadcast_to(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), (n, 2, 3)).copy()
    Dp = np.zeros((n, 2, 2))
    A, B, _ = ad.servo_system(Ap, Bp, Cp, Dp)
    Q = np.diag([2500.0, 2500.0, 0.0, 100.0, 100.0])
    K = np.stack([np.linalg.solve(np.eye(2), B[i].T @ scipy.linalg.solve_continuous_are(A[i], B[i], Q, np.eye(2)))
                  for i in range(n)])
    return Ap, Bp, Cp, Dp, K


def best(fn, repeat: int = 3) -> float:
    out = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def main(n: int = 1000) -> None:
    plants = lateral_servo(n)
    A, B, _ = ad.servo_system(*plants[:4])
    A_cl = A - B @ plants[4]
    for mode, nu in (("mrac", 0.1), ("observer", 0.01)):
        spec = ad.parse_adaptive({"mode": mode, "nu": nu, "gamma": 1.0, "lambda_min": 0.3, "noise_bound": 0.01,
                                  "regressor": ["state", "bias", "abs(beta)*p"]}, "bench", LOOP)
        ad.adaptive_design(*(a[:10] for a in plants), spec)  # warm up
        t = best(lambda: ad.adaptive_design(*plants, spec))
        des = ad.adaptive_design(*plants, spec)
        print(f"adaptive_design  {mode:8s} nu={nu:<5g} N={n}: {1e6 * t / n:7.1f} us/point "
              f"(designed {des.designed.sum()}, max residuals {np.nanmax(des.lyapunov_residual):.1e}, "
              f"{np.nanmax(des.riccati_residual):.1e})")
    m = min(n, 200)
    r = nu / (1 + nu)
    Qn = np.eye(5) + np.eye(5) / r

    def loop() -> None:
        for i in range(m):
            scipy.linalg.solve_continuous_lyapunov(A_cl[i].T, -np.eye(5))
            scipy.linalg.solve_continuous_are(A_cl[i].T, np.eye(5), Qn, r * np.eye(5))

    print(f"scipy per-point loop (lyapunov + are)      : {1e6 * best(loop) / m:7.1f} us/point")

    rng = np.random.default_rng(1)
    gamma = spec.gamma_vector
    kw = dict(theta_max=np.nan_to_num(des.theta_max, nan=1.0), e0=np.nan_to_num(des.e0), e_sigma=0.1, eps=0.1)
    for k in (1, n):
        th, e, ph = rng.normal(size=(k, 7, 2)), rng.normal(size=(k, 5)), rng.normal(size=(k, 7))
        WB = np.nan_to_num(des.WB[:k])
        kk = {key: (v[:k] if isinstance(v, np.ndarray) else v) for key, v in kw.items()}
        reps = 2000 if k == 1 else 20
        t = best(lambda: [ad.theta_step(th, e, ph, WB, gamma, 0.01, **kk) for _ in range(reps)]) / reps
        print(f"theta_step N={k:<5d}: {1e6 * t:8.1f} us per call ({1e6 * t / k:.2f} us/point)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)

"""Time :func:`schedgen.analysis.margins.compute_margins` per grid point and loop.

Two loops over N random points: a 3-state / 2-input lateral-like loop (beta, p, r; aileron and
rudder with second- and first-order actuators and a delay) and a 2-state / 1-input pitch loop
(alpha, q; first-order elevator actuator). Gains come from an LQR PI design per point.

Usage: ``python bench/margins_speed.py [N]`` (default 1600).
"""

from __future__ import annotations

import sys
import time

import numpy as np
import scipy.linalg as sla

from schedgen.analysis.margins import Dynamics, MarginsSpec, compute_margins


def _lqr_pi(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    p = C.shape[0]
    At = np.block([[A, np.zeros((n, p))], [C, np.zeros((p, p))]])
    Bt = np.vstack([B, np.zeros((p, m))])
    P = sla.solve_continuous_are(At, Bt, np.eye(n + p), np.eye(m))
    K = Bt.T @ P
    return K[:, n:], K[:, :n]


def _loops(N: int, rng: np.random.Generator):
    lat, lon = [], []
    for _ in range(N):
        s = rng.uniform(0.5, 2.0)
        A = np.array([[-0.3 * s, 0.05, -1.0], [-8.0 * s, -2.0 * s, 0.6], [3.0 * s, -0.05, -0.4 * s]])
        A += 0.05 * rng.normal(size=A.shape)
        B = np.array([[0.0, 0.03], [-10.0 * s, 1.5], [-0.5, -4.0 * s]])
        C = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
        lat.append((A, B, C, *_lqr_pi(A, B, C)))
        A = np.array([[-1.0 * s, 0.95], [-5.0 * s * rng.uniform(0.5, 1.5), -1.5 * s]])
        B = np.array([[-0.1], [-12.0 * s]])
        C = np.array([[0.0, 1.0]])
        lon.append((A, B, C, *_lqr_pi(A, B, C)))
    return [np.stack(x) for x in zip(*lat)], [np.stack(x) for x in zip(*lon)]


def main(N: int = 1600) -> None:
    rng = np.random.default_rng(0)
    lat, lon = _loops(N, rng)
    spec = MarginsSpec(
        actuators={
            "aileron": Dynamics("second_order", natural_frequency=69.1, damping=0.707),
            "rudder": Dynamics("first_order", time_constant=0.0495),
            "elevator": Dynamics("first_order", time_constant=0.0495),
        },
        delays={"aileron": 0.01},
    )
    cases = [
        ("lateral 3-state/2-input, actuators + delay", lat, ["aileron", "rudder"], ["beta", "p", "r"], spec),
        ("lateral 3-state/2-input, bare plant", lat, ["aileron", "rudder"], ["beta", "p", "r"], MarginsSpec()),
        ("pitch 2-state/1-input, actuator", lon, ["elevator"], ["alpha", "q"], spec),
        ("pitch 2-state/1-input, bare plant", lon, ["elevator"], ["alpha", "q"], MarginsSpec()),
    ]
    for label, (A, B, C, KI, KPx), inputs, states, sp in cases:
        D = np.zeros((N, C.shape[1], B.shape[2]))
        compute_margins(A[:8], B[:8], C[:8], D[:8], KI[:8], KPx[:8], inputs, states, sp)  # warm up
        t0 = time.perf_counter()
        res = compute_margins(A, B, C, D, KI, KPx, inputs, states, sp)
        dt = time.perf_counter() - t0
        print(f"{label:45s} N={N}: {dt / N * 1e6:8.1f} us per point per loop "
              f"({dt:.2f} s; {int(res.stable.sum())} stable, {int(res.meets_requirements.sum())} meet requirements)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1600)

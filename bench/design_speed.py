"""Time schedgen.design.lqr_pi.design_points on N = 1600 random stable-ish 3-state lateral plants.

Usage: python bench/design_speed.py [N]
Prints microseconds per grid point (best of 3) for each reference-model type; about half of it is
the batched eigendecomposition of the servomechanism Hamiltonians (one 10 x 10 per point), the
rest the existence checks, the closed-loop eigenvalues, the Newton-Kleinman and reference-block
solves and the residuals.
"""

from __future__ import annotations

import sys
import time
from types import SimpleNamespace

import numpy as np

from schedgen.design import design_points, parse_design

REFERENCES = {
    "first_order": {"type": "first_order", "time_constants": [0.5, 1.0]},
    "second_order": {"type": "second_order", "natural_frequency": [3.0, 2.0], "damping": [0.7, 0.9]},
    "none": {"type": "none"},
    "lqr_servo": {"type": "lqr_servo"},
}


def random_lateral(n: int, seed: int = 0):
    """F-16-like lateral plants (beta, p, r) with +-30 % random derivative scatter."""
    rng = np.random.default_rng(seed)
    A0 = np.array([[-0.322, 0.0364, -0.9917], [-30.65, -3.678, 0.6646], [8.54, -0.0254, -0.4764]])
    B0 = np.array([[0.0003, 0.0008], [-0.7333, 0.1315], [-0.0319, -0.062]])
    A = A0 * rng.uniform(0.7, 1.3, size=(n, 3, 3))
    B = B0 * rng.uniform(0.7, 1.3, size=(n, 3, 2))
    C = np.broadcast_to(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), (n, 2, 3)).copy()
    D = np.zeros((n, 2, 2))
    return A, B, C, D


def main(n: int = 1600) -> None:
    model = SimpleNamespace(states=["beta", "p", "r"], inputs=["aileron", "rudder"], outputs=["p_stab"])
    plants = random_lateral(n)
    for kind, ref in REFERENCES.items():
        (loop,) = parse_design(
            [{"name": "lateral", "states": ["beta", "p", "r"], "inputs": ["aileron", "rudder"],
              "outputs": ["p", "beta"], "reference_model": ref,
              "weights": {"integral": [10.0, 10.0], "state": [0.1, 0.1, 0.1], "input": [1.0, 1.0]}}],
            model,
        )
        design_points(*(a[:10] for a in plants), loop)  # warm up
        dt = np.inf
        for _ in range(3):  # best of 3: the machine may be shared
            t0 = time.perf_counter()
            res = design_points(*plants, loop)
            dt = min(dt, time.perf_counter() - t0)
        print(f"{kind:13s} N={n}: {dt / n * 1e6:7.1f} us per point, designed {int(res.designed.sum())}/{n}, "
              f"max residual {np.nanmax(res.riccati_residual):.1e}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1600)

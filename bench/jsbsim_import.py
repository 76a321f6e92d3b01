"""Speed of the JSBSim import against JSBSim itself (not a test; prints figures).

    python bench/jsbsim_import.py

Per aircraft: model build time (XML parse + CasADi graph), graph size, one dynamics evaluation
from Python and per point when mapped over 1000 points, schedgen's trim of a 5 x 7 grid
(points/s), and JSBSim 1.3.3's own ``do_trim`` per point on the same aircraft (direct FCS, flat
planet: the test oracle) for comparison.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from jsbsim_oracle import Oracle

from schedgen.config import Condition, TrimOptions
from schedgen.envelope.trim import trim_grid
from schedgen.models.jsbsim.model import build_with_diagnostics

CASES = {
    "c172x": (np.linspace(1000.0, 9000.0, 5), np.linspace(100.0, 190.0, 7)),
    "f16": (np.linspace(5000.0, 35000.0, 5), np.linspace(500.0, 950.0, 7)),
}


def main() -> None:
    for name, (alts, vts) in CASES.items():
        t = time.perf_counter()
        model, _, _ = build_with_diagnostics(name)
        t_build = time.perf_counter() - t
        x = np.zeros(model.nx)
        x[0], x[1], x[11] = vts.mean(), 0.05, alts.mean()
        if model.nx > 12:
            x[12] = 2200.0
        u = np.array([0.6, 0.0, 0.0, 0.0])
        n = 2000
        t = time.perf_counter()
        for _ in range(n):
            model.dynamics(x, u)
        t_eval = (time.perf_counter() - t) / n
        fm = model.dynamics.map(1000)
        X, U = np.tile(x, (1000, 1)).T, np.tile(u, (1000, 1)).T
        t = time.perf_counter()
        for _ in range(10):
            fm(X, U)
        t_map = (time.perf_counter() - t) / 10000
        t = time.perf_counter()
        res = trim_grid(model, alts, vts, Condition(0.0, 0.0, 0.0), TrimOptions())
        t_trim = time.perf_counter() - t
        oracle = Oracle(name, Path(tempfile.mkdtemp()), dict(model.parameters))
        t = time.perf_counter()
        ok = 0
        for h in alts:
            for v in vts:
                ok += oracle.trim(float(h), float(v)) is not None
        t_jsb = (time.perf_counter() - t) / (len(alts) * len(vts))
        print(
            f"{name}: build {t_build:.2f} s ({model.dynamics.n_nodes()} SX nodes); dynamics {t_eval * 1e6:.0f} us/call, "
            f"{t_map * 1e6:.1f} us/point mapped; schedgen trim {res.feasible.sum()}/{res.feasible.size} points in {t_trim:.2f} s "
            f"({res.feasible.size / t_trim:.0f} points/s, largest residual {np.nanmax(res.residual):.1e}); "
            f"JSBSim do_trim {t_jsb * 1e3:.1f} ms/point ({ok} converged)"
        )


if __name__ == "__main__":
    main()

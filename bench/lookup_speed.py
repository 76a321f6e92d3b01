"""Time :meth:`schedgen.schedule.lookup.Schedule.lookup`: queries/s vectorized and microseconds per scalar call.

Usage: ``python bench/lookup_speed.py [SCHEDULE.h5] [N]``. Without a file, the bundled F-16
config (``configs/f16.toml``, which must have ``[[design]]`` tables) is trimmed and designed
into a temporary file first. Random queries are uniform over the whole grid; ``holes="nearest"``
so that queries near the infeasible corners are answered (the hole test is timed too).
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from schedgen.schedule import GAIN_FIELDS, HoleFilledWarning, open_schedule

ROOT = Path(__file__).resolve().parent.parent


def _schedule(tmp: Path) -> Path:
    from schedgen.run import pipeline

    cfg = pipeline.load_config(ROOT / "configs" / "f16.toml")
    if not cfg.design:
        raise SystemExit("configs/f16.toml has no [[design]] tables; pass a schedule file")
    env = pipeline.trim_envelope(cfg)
    path = tmp / "f16.h5"
    pipeline.write_trim(env, path)
    pipeline.write_design(path, env, pipeline.design_envelope(env, cfg.design))
    return path


def _best(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    args = sys.argv[1:]
    n = int(args[1]) if len(args) > 1 else 1_000_000
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args[0]) if args else _schedule(Path(tmp))
        sched = open_schedule(path)
    warnings.simplefilter("ignore", HoleFilledWarning)
    rng = np.random.default_rng(0)
    q = {a: rng.uniform(v[0], v[-1], n) for a, v in sched.breakpoints.items()}
    qs = {a: float(v[len(v) // 2] * 0.97 + v[0] * 0.03) for a, v in sched.breakpoints.items()}
    print(f"{path.name}: axes {dict(zip(sched.axes, sched.shape))}, loops {list(sched.loops)}")
    for loop in sched.loops:
        L = sched.loop(loop)
        width = sum(int(np.prod(s)) for s in L.shapes.values())
        for method in ("linear", "nearest", "cubic"):
            t_all = _best(lambda: sched.lookup(loop, method=method, holes="nearest", **q), 3)
            t_gain = _best(lambda: sched.lookup(loop, method=method, holes="nearest", fields=GAIN_FIELDS, **q), 3)
            k = 20000
            t0 = time.perf_counter()
            for _ in range(k):
                sched.lookup(loop, method=method, holes="nearest", **qs)
            t_s = (time.perf_counter() - t0) / k
            print(f"  {loop:8s} {method:7s}: vectorized {n / t_all / 1e6:6.2f} M queries/s (all {width} values), "
                  f"{n / t_gain / 1e6:6.2f} M/s (gains only); scalar {t_s * 1e6:6.1f} us/call")


if __name__ == "__main__":
    main()

"""What tuning costs: the design stage of the bundled F-16 envelope with and without [design.tune].

Usage: python bench/tune_speed.py [CONFIG [wall|cpu]]   (default configs/f16.toml, wall)

``cpu`` times with the process CPU clock, which a machine shared with other jobs inflates less
than wall time (run with OPENBLAS_NUM_THREADS=1 so that CPU time is single-threaded).

Trims the envelope once, then times (best of 3, one process, one thread of numpy's choosing) the
design stage with the config's [design.tune] tables and with them removed, per loop, and prints
what the tuned design achieves on the linear closed loop with the actuators: points meeting every
goal, each goal separately, and the median/worst rise-time ratio and peak tracking error.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from schedgen.design.grid import design_envelope
from schedgen.run import pipeline

CLOCK = time.perf_counter


def best_of(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = CLOCK()
        out = fn()
        best = min(best, CLOCK() - t0)
    return best, out


def main(path: str = "configs/f16.toml", clock: str = "wall") -> None:
    global CLOCK
    CLOCK = time.process_time if clock == "cpu" else time.perf_counter
    cfg = pipeline.load_config(Path(path))
    t0 = time.perf_counter()
    env = pipeline.trim_envelope(cfg)
    print(f"{path}: {env.feasible.size} grid points, {int(env.feasible.sum())} trimmed in {time.perf_counter() - t0:.2f} s")
    total_plain = total_tuned = 0.0
    for loop in cfg.design:
        plain = dataclasses.replace(loop, tune=None)
        t_plain, _ = best_of(lambda: design_envelope(env, [plain]))
        total_plain += t_plain
        if loop.tune is None:
            print(f"  {loop.name}: no [design.tune]; design {t_plain:.3f} s")
            continue
        t_tuned, (d,) = best_of(lambda: design_envelope(env, [loop]))
        total_tuned += t_tuned - t_plain
        t, r = d.tune, d.result
        ok = r.designed == 1
        print(f"  {loop.name}: design {t_plain:.3f} s untuned, {t_tuned:.3f} s tuned (+{t_tuned - t_plain:.2f} s); "
              f"{int(t.tuned[ok].sum())}/{int(ok.sum())} designed points meet all goals; margins met at {int(t.margins_met[ok].sum())}")
        for j, y in enumerate(loop.outputs):
            ratio, te = t.rise_time_ratio[ok, j], t.tracking_error_peak[ok, j]
            line = f"    {y}: rise time ratio median {np.median(ratio):.2f}, worst {np.max(ratio):.2f}"
            if loop.tune.rise_time_ratio is not None:
                line += f" (<= {loop.tune.rise_time_ratio:g} at {int((ratio <= loop.tune.rise_time_ratio).sum())})"
            line += f"; peak tracking error median {np.median(te):.3f}, worst {np.max(te):.3f}"
            if loop.tune.tracking_error is not None:
                line += f" (<= {loop.tune.tracking_error:g} at {int((te <= loop.tune.tracking_error).sum())})"
            bound = t.tracking_error_bound[ok, j]
            if np.isfinite(bound).any():
                line += f"; RHP-zero lower bound median {np.nanmedian(bound):.3f}, max {np.nanmax(bound):.3f}"
            print(line)
    print(f"design stage: {total_plain:.3f} s untuned, {total_plain + total_tuned:.3f} s with tuning "
          f"(tuning adds {total_tuned:.2f} s on one process, {'CPU' if clock == 'cpu' else 'wall'} time)")


if __name__ == "__main__":
    main(*sys.argv[1:])

"""The trim's C kernel against its numpy path on the F-16 and Aerosonde grids.

Usage::

    python bench/trim_kernel.py            # 40 x 40 grids
    python bench/trim_kernel.py --size 20

Trims every point of the F-16 grid of bench/_configs.py (configs/f16.toml, altitude 0-40,000 ft,
airspeed 150-900 ft/s) and of an Aerosonde grid reaching beyond its data (configs/aerosonde.toml,
altitude 0-6,000 m, airspeed 8-45 m/s) twice: with the kernel (schedgen/envelope/trim_kernel.c)
and with the numpy solves (``native = None``). Prints the CPU seconds of each, the kernel's
CasADi evaluations, whether feasible masks, methods and reasons are identical, and the largest
relative difference of the trims (x, u) and of the residuals of points without a trim. Needs the
compiled libraries in the cache (run the pipeline once, or this script twice).
"""

from __future__ import annotations

import argparse
import re
import sys
import time

import numpy as np
from _configs import ROOT, f16_grid  # noqa: E402 - bench/ is on sys.path when run as a script

from schedgen import models
from schedgen.envelope.trim import functions, trim_grid
from schedgen.run import pipeline


def _aerosonde(n: int) -> str:
    grid = (f"[grid]\naltitude = {{ start = 0.0, stop = 6000.0, num = {n} }}\n"
            f"airspeed = {{ start = 8.0, stop = 45.0, num = {n} }}\n\n")
    return re.sub(r"^\[grid\]\n.*?(?=^\[)", grid, (ROOT / "configs" / "aerosonde.toml").read_text(), count=1,
                  flags=re.S | re.M)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=40, help="grid size n (n x n points)")
    n = parser.parse_args().size
    for name, text, model in (("F-16", f16_grid(n), models.load("f16", xcg=0.35)),
                              ("Aerosonde", _aerosonde(n), models.load("aerosonde"))):
        cfg = pipeline.parse_config(text, base_dir=ROOT / "configs")
        alt, spd = cfg.axes[0].values, cfg.axes[1].values
        F = functions(model)
        native = F.native
        if native is None:
            sys.exit("trim_kernel: no kernel (compiled libraries not cached yet, no compiler, or SCHEDGEN_COMPILE=0); "
                     "run again in a few seconds")
        trim_grid(model, alt, spd, cfg.condition, cfg.trim)  # maps and caches warm
        native.stats[:] = 0
        t = time.process_time()
        a = trim_grid(model, alt, spd, cfg.condition, cfg.trim)
        t_c = time.process_time() - t
        F.native = None
        try:
            t = time.process_time()
            b = trim_grid(model, alt, spd, cfg.condition, cfg.trim)
            t_np = time.process_time() - t
        finally:
            F.native = native
        both = (a.feasible == 1) & (b.feasible == 1)
        rel = max(float((np.abs(getattr(a, f)[both] - getattr(b, f)[both]) / np.maximum(np.abs(getattr(b, f)[both]), 1.0)).max(initial=0.0))
                  for f in ("x", "u"))
        big = np.isfinite(b.residual) & (b.residual >= cfg.trim.tolerance)
        rrel = float((np.abs(a.residual[big] - b.residual[big]) / b.residual[big]).max(initial=0.0))
        print(f"{name} {n} x {n} ({int(a.feasible.sum())} feasible): kernel {t_c:.3f} s CPU, numpy {t_np:.3f} s; "
              f"{native.stats[0]} Jacobian and {native.stats[1]} residual evaluations")
        print(f"  identical: feasible {bool((a.feasible == b.feasible).all())}, methods {a.method == b.method}, "
              f"reasons {a.reason == b.reason}; trims within {rel:.1e} relative, residuals of points without a "
              f"trim within {rrel:.1e}")


if __name__ == "__main__":
    main()

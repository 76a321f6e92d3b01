"""Time every pipeline stage on F-16 grids of about 100, 1,600 and 10,000 points.

Usage::

    python bench/pipeline.py                  # 10x10, 40x40, 100x100 grids, all cores
    python bench/pipeline.py --sizes 10 40 --workers 1

Each grid runs in a fresh subprocess (so peak memory is per run: the parent's and its worker
processes' maximum resident set sizes). Printed per stage: compute seconds summed over workers
and points per second; then the wall time of the whole `pipeline.run` (chunking, workers,
assembling and writing the file), the CPU time of the run (the parent's and its workers',
``getrusage``) per point, and the peak memory. ``--repeat R`` runs each grid R times and reports
the minimum wall and CPU time (the machine may be shared; CPU time is the steadier figure).
Grids above 20,000 points are streamed into the file. The design loops and margins settings
are those of configs/f16.toml; only the grid changes, and its per-point weight tuning
([design.tune], bench/tune_speed.py) is left out unless ``--tune`` is given (the speed targets
are for the fixed-weight pipeline). Compiled model code is used when it is in
the cache (run once to build it: the first run of a model compiles in the background).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _configs import ROOT, f16_grid  # noqa: E402 - bench/ is on sys.path when run as a script


def one(n: int, workers: int, tune: bool = False) -> dict:
    """Run the pipeline once on an n x n grid; return the timings."""
    from schedgen.run import pipeline

    text = f16_grid(n, tune=tune)
    cfg = pipeline.parse_config(text, base_dir=ROOT / "configs")

    def cpu() -> float:
        a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime

    with tempfile.TemporaryDirectory() as tmp:
        c0, t0 = cpu(), time.perf_counter()
        result = pipeline.run(cfg, Path(tmp) / "bench.h5", workers=workers, simulate=False)
        wall, used = time.perf_counter() - t0, cpu() - c0
        size = (Path(tmp) / "bench.h5").stat().st_size
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {
        "points": n * n,
        "feasible": int(result.env.feasible.sum()),
        "wall": wall,
        "cpu": used,
        "stages": [(t.stage, t.seconds, t.points) for t in result.timings],
        "parent_mb": own / 1024,
        "worker_mb": kids / 1024,
        "file_mb": size / 2**20,
        "workers": workers,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 40, 100], help="grid sizes n (n x n points)")
    parser.add_argument("--workers", type=int, default=0, help="worker processes (0: all cores)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per grid; minimum wall and CPU time reported")
    parser.add_argument("--tune", action="store_true", help="keep the config's [design.tune] tables")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    workers = args.workers or len(os.sched_getaffinity(0))
    if args.one:
        print(json.dumps(one(args.one, workers, args.tune)))
        return
    print(f"machine: {os.cpu_count()} CPUs, {platform.platform()}, python {platform.python_version()}; workers {workers}")
    for n in args.sizes:
        runs = []
        for _ in range(args.repeat):
            out = subprocess.run([sys.executable, __file__, "--one", str(n), "--workers", str(workers),
                                  *(["--tune"] if args.tune else [])],
                                 capture_output=True, text=True, check=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        r = min(runs, key=lambda x: x["wall"])
        cpu = min(x["cpu"] for x in runs)
        walls = ", ".join(f"{x['wall']:.3f}" for x in runs)
        print(f"\nF-16 grid {n} x {n} = {r['points']} points ({r['feasible']} feasible)")
        print(f"  {'stage':<16} {'seconds':>9} {'points':>8} {'points/s':>10}")
        for stage, seconds, points in r["stages"]:
            rate = points / seconds if seconds > 0 else float("inf")
            print(f"  {stage:<16} {seconds:9.3f} {points:8d} {rate:10.0f}")
        print(f"  {'run (wall)':<16} {r['wall']:9.3f} {r['points']:8d} {r['points'] / r['wall']:10.0f}"
              f"   (min of {len(runs)}: {walls})")
        print(f"  CPU {cpu:.3f} s = {cpu / r['points'] * 1e3:.3f} ms/point (parent + workers, min of {len(runs)})")
        print(f"  peak memory: parent {r['parent_mb']:.0f} MB, largest worker {r['worker_mb']:.0f} MB; "
              f"file {r['file_mb']:.0f} MB")


if __name__ == "__main__":
    main()

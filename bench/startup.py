"""Fixed cost of ``schedgen run``: wall time of a 1-point F-16 run, and where it goes.

Usage: python bench/startup.py [RUNS]

Runs ``schedgen run CONFIG -o OUT --no-simulate`` RUNS times (default 7) as a fresh process
(``OMP_NUM_THREADS=1``, bytecode caches allowed) on ``configs/f16.toml`` cut to one grid point,
and prints the minimum and median wall time and the minimum CPU time (user + system, less
sensitive to other processes on the machine than the wall time). Then one more run, in a child process that wraps
the pipeline's phases with timers, prints the breakdown: interpreter start, imports, config
parsing (of which the model build), compute, HDF5 write, and the rest (CLI, output, exit).
The issue-14 target for the minimum is 0.45 s on the 2-core reference machine; other processes
on the machine inflate every figure, so the load average is printed too.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _configs import ROOT, f16_grid  # noqa: E402

# the child: the real CLI (typer app, same arguments), with timers around its phases
CHILD = r"""
import contextlib, json, sys, time
clock = time.process_time if "--cpu" in sys.argv else time.perf_counter
sys.argv = [a for a in sys.argv if a != "--cpu"]
t_start = clock()
import schedgen.cli
import schedgen.run.pipeline as P
t_import = clock()
import schedgen.config as C
import schedgen.run.parallel as R
from schedgen.schedule import file as F
spent = {}

def timed(module, name, key):
    inner = getattr(module, name)
    def wrapper(*args, **kwargs):
        t = clock()
        try:
            return inner(*args, **kwargs)
        finally:
            spent[key] = spent.get(key, 0.0) + clock() - t
    setattr(module, name, wrapper)

timed(P, "load_config", "config")
timed(C, "load", "model build")
timed(P, "execute", "compute")
def timed_block(module, name, key):
    inner = getattr(module, name)
    @contextlib.contextmanager
    def wrapper(*args, **kwargs):
        t = clock()
        try:
            with inner(*args, **kwargs) as f:
                yield f
        finally:
            spent[key] = spent.get(key, 0.0) + clock() - t
    setattr(module, name, wrapper)

timed_block(P, "atomic_new_file", "write")
for name in ("write_envelope", "write_design", "write_margins"):
    timed(P if name == "write_envelope" else F, name, "write: " + name)
code = 0
try:
    schedgen.cli.app(sys.argv[1:])
except SystemExit as exc:
    code = exc.code or 0
spent["imports (cli + pipeline)"] = t_import - t_start
spent["main"] = clock() - t_start
print("SPENT " + json.dumps(spent), file=sys.stderr)
sys.exit(code)
"""


def main(runs: int = 7) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    exe = Path(sys.executable).with_name("schedgen")
    # the config names the model by reference relative to configs/: it must sit there
    fd, cfg = tempfile.mkstemp(prefix=".startup-", suffix=".toml", dir=ROOT / "configs")
    os.close(fd)
    out = Path(tempfile.mkdtemp(prefix="schedgen-startup-")) / "one.h5"
    try:
        Path(cfg).write_text(f16_grid(1))
        args = ["run", cfg, "-o", str(out), "--no-simulate", "--quiet"]
        cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "schedgen.cli"]
        walls, cpus = [], []
        for _ in range(runs + 1):  # the first run warms the page cache and the compiled-code cache
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            subprocess.run([*cmd, *args], env=env, check=True, stdout=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
        walls, cpus = walls[1:], cpus[1:]
        t_python = _child_time([sys.executable, "-c", "pass"], env)
        spent = {}
        for mode in ("wall", "cpu"):  # the phases by the wall clock, then by CPU time
            extra = ["--cpu"] if mode == "cpu" else []
            t_child, err = _child_time([sys.executable, "-c", CHILD, *args, *extra], env, capture=True, cpu=mode == "cpu")
            found = json.loads(next(line[6:] for line in err.splitlines() if line.startswith("SPENT ")))
            spent[mode] = (t_child, found, t_python[mode == "cpu"])
    finally:
        Path(cfg).unlink(missing_ok=True)
        out.unlink(missing_ok=True)
        out.parent.rmdir()
    load = os.getloadavg()
    print(f"schedgen run, 1 F-16 point, --no-simulate: min {min(walls):.3f} s, median {statistics.median(walls):.3f} s "
          f"over {runs} runs; CPU (user + sys) min {min(cpus):.3f} s (load average {load[0]:.2f} {load[1]:.2f} "
          f"on {os.cpu_count()} cores)")
    print(f"breakdown of one instrumented run (wall {spent['wall'][0]:.3f} s, CPU {spent['cpu'][0]:.3f} s):")
    print(f"  {'':<44} {'wall':>7} {'CPU':>7}")
    rows: dict[str, list[float]] = {}
    for mode, (t_child, found, t_python) in spent.items():
        writes = {k: v for k, v in found.items() if k.startswith("write: ")}
        parts = [("interpreter start (python -c pass)", t_python),
                 ("imports (cli + pipeline)", found["imports (cli + pipeline)"]),
                 ("config (parse + model build)", found.get("config", 0.0)),
                 ("  of which model build", found.get("model build", 0.0)),
                 ("compute (trim, linearize, design, margins)", found.get("compute", 0.0)),
                 ("write (the atomic_new_file block)", found.get("write", 0.0)),
                 *((f"  {k[7:]}", v) for k, v in writes.items()),
                 ("  file image, fsync, rename", found.get("write", 0.0) - sum(writes.values()))]
        accounted = found["imports (cli + pipeline)"] + found.get("config", 0.0) + found.get("compute", 0.0) + found.get("write", 0.0)
        parts += [("rest of main (CLI, lazy imports, summary)", found["main"] - accounted),
                  ("exit and process overhead", t_child - t_python - found["main"])]
        for label, seconds in parts:
            rows.setdefault(label, []).append(seconds)
    for label, (wall, cpu) in rows.items():
        print(f"  {label:<44} {wall:7.3f} {cpu:7.3f}")


def _child_time(cmd: list[str], env: dict[str, str], capture: bool = False, cpu: bool = False) -> Any:
    """Wall and CPU seconds of running ``cmd`` (and its stderr, with ``capture``)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    done = subprocess.run(cmd, env=env, check=True, capture_output=capture, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    if capture:
        return (cpu_s if cpu else wall), done.stderr
    return wall, cpu_s

if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 7)

"""schedgen's trim + linearization vs. JSBSim's trim + FGLinearization on the same F-16 grid points.

What it measures
----------------
The time to trim and linearize an F-16 over an altitude x airspeed grid (the grid of
``bench/vs_python_control.py``: altitude 0-40,000 ft, airspeed 200-900 ft/s, ``--grid N`` gives
N x N, default 40 x 40), done two ways:

* **schedgen**: ``pipeline.trim_envelope`` on ``configs/f16.toml`` with that grid (vectorized
  Newton trim with continuation and the bounded least-squares explainer, CasADi AD
  linearization; one worker). Stage times are the pipeline's own; the CPU time of the call is
  measured with ``time.process_time``.
* **JSBSim** 1.3.3 (``pip install jsbsim``), its bundled ``f16`` aircraft, point by point:
  ``ic/h-sl-ft``, ``ic/vt-fps``, ``ic/gamma-deg = 0``, ``run_ic()``, engine running, then
  ``do_trim(1)`` (JSBSim's full trim) and, where the trim succeeded, ``FGLinearization(fdm)``
  (its finite-difference state-space model: 12 states, 4 inputs).

The two F-16s are not the same aircraft data (schedgen: Stevens, Lewis & Johnson Appendix A;
JSBSim: its own f16.xml with a flight-control system), so the trims differ and so do the
trimmable regions; the comparison is of the work done per point, and the trimmed alpha and
throttle are listed side by side so that the reader can see both did comparable work.

JSBSim is slow, so by default it runs on ``--subset`` points (default 25) spread evenly over the
grid and its times are extrapolated as (time per subset point) x N; ``--full`` runs every point.
Each side runs ``--repeat`` times (default 3); the best time of each is reported (the machine may
be shared).

Usage: ``python bench/vs_jsbsim.py [--grid N] [--subset K | --full] [--repeat R]``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import io  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from vs_python_control import CONFIG, benchmark_config_text  # noqa: E402

from schedgen.run import pipeline  # noqa: E402


def run_schedgen(text: str, repeat: int):
    best = {"trim": math.inf, "linearize": math.inf, "cpu": math.inf, "wall": math.inf}
    env = None
    for _ in range(repeat):
        cfg = pipeline.parse_config(text, base_dir=CONFIG.parent)
        timings: list = []
        c0, t0 = time.process_time(), time.perf_counter()
        env = pipeline.trim_envelope(cfg, timings=timings, workers=1)
        best["cpu"] = min(best["cpu"], time.process_time() - c0)
        best["wall"] = min(best["wall"], time.perf_counter() - t0)
        for t in timings:
            best[t.stage] = min(best[t.stage], t.seconds)
    return best, env


class JSBSimF16:
    """JSBSim's bundled f16, trimmed and linearized point by point."""

    def __init__(self) -> None:
        import jsbsim

        self.jsbsim = jsbsim
        with contextlib.redirect_stdout(io.StringIO()):
            self.fdm = jsbsim.FGFDMExec(None)
            self.fdm.set_debug_level(0)
            self.fdm.load_model("f16")

    def trim(self, h_ft: float, vt_fps: float) -> bool:
        fdm = self.fdm
        fdm["ic/h-sl-ft"], fdm["ic/vt-fps"] = h_ft, vt_fps
        fdm["ic/gamma-deg"], fdm["ic/beta-deg"], fdm["ic/phi-deg"] = 0.0, 0.0, 0.0
        fdm.run_ic()
        fdm["propulsion/engine/set-running"] = 1
        try:
            fdm.do_trim(1)
        except self.jsbsim.TrimFailureError:
            return False
        return True

    def linearize(self):
        lin = self.jsbsim.FGLinearization(self.fdm)
        return np.array(lin.system_matrix), np.array(lin.input_matrix)


def run_jsbsim(points, repeat: int):
    sim = JSBSimF16()
    best = {"trim": math.inf, "linearize": math.inf}
    out = []
    for _ in range(repeat):
        t_trim = t_lin = 0.0
        out = []
        with contextlib.redirect_stdout(io.StringIO()):
            for h, v in points:
                t0 = time.perf_counter()
                ok = sim.trim(h, v)
                t_trim += time.perf_counter() - t0
                row = {"ok": ok, "alpha_deg": sim.fdm["aero/alpha-deg"], "throttle": sim.fdm["fcs/throttle-cmd-norm"]}
                if ok:
                    t0 = time.perf_counter()
                    row["A"], row["B"] = sim.linearize()
                    t_lin += time.perf_counter() - t0
                out.append(row)
        best["trim"], best["linearize"] = min(best["trim"], t_trim), min(best["linearize"], t_lin)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid", type=int, default=40)
    ap.add_argument("--subset", type=int, default=25)
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    try:
        import jsbsim
    except ImportError:
        raise SystemExit("this benchmark needs JSBSim: pip install jsbsim==1.3.3") from None

    n = args.grid
    N = n * n
    print(f"machine: {os.cpu_count()} CPUs, {platform.platform()}; python {platform.python_version()}, "
          f"jsbsim {jsbsim.__version__}")
    print(f"grid: {n} x {n} = {N} points, altitude 0-40000 ft x airspeed 200-900 ft/s; best of {args.repeat}\n")
    t_sg, env = run_schedgen(benchmark_config_text(n), args.repeat)
    alt, spd = env.axes[0][1], env.axes[1][1]
    grid = [(float(a), float(v)) for a in alt for v in spd]
    idx = list(range(N)) if args.full or args.subset >= N else \
        sorted(set(np.linspace(0, N - 1, max(1, args.subset)).round().astype(int).tolist()))
    t_js, res = run_jsbsim([grid[k] for k in idx], args.repeat)
    scale = N / len(idx)
    star = "*" if scale != 1 else ""
    print(f"{'stage':<11}{'schedgen [s]':>14}{'JSBSim [s]':>14}{'speed-up':>10}")
    tot_js = 0.0
    for s in ("trim", "linearize"):
        js = t_js[s] * scale
        tot_js += js
        print(f"{s:<11}{t_sg[s]:>14.4f}{js:>13.3f}{star:1}{js / t_sg[s]:>9.0f}x")
    tot_sg = t_sg["trim"] + t_sg["linearize"]
    print(f"{'total':<11}{tot_sg:>14.4f}{tot_js:>13.3f}{star:1}{tot_js / tot_sg:>9.0f}x")
    print(f"schedgen CPU time of the call {t_sg['cpu']:.4f} s ({t_sg['cpu'] / N * 1e3:.3f} ms/point), "
          f"wall {t_sg['wall']:.4f} s; JSBSim {tot_js / N * 1e3:.1f} ms/point")
    if star:
        print(f"* JSBSim ran {len(idx)} of {N} points spread over the grid; shown: time per point x {N} (--full runs all)")
    feas = env.feasible.ravel()
    ai = env.states.index("alpha")
    x, u = env.x.reshape(N, -1), env.u.reshape(N, -1)
    ok_js = np.array([r["ok"] for r in res])
    print(f"\ntrimmed on the JSBSim points: schedgen {int(feas[idx].sum())}/{len(idx)}, JSBSim {int(ok_js.sum())}/{len(idx)}")
    print("point (h ft, vt ft/s): schedgen alpha deg / throttle | JSBSim alpha deg / throttle (different aircraft data)")
    for j, k in enumerate(idx):
        a = f"{math.degrees(x[k, ai]):6.2f} / {u[k, 0]:.3f}" if feas[k] else f"{'-':>6}   (no trim)"
        b = f"{res[j]['alpha_deg']:6.2f} / {res[j]['throttle']:.3f}" if res[j]["ok"] else f"{'-':>6}   (trim failed)"
        print(f"  {grid[k][0]:7.0f} {grid[k][1]:5.0f}: {a} | {b}")


if __name__ == "__main__":
    main()

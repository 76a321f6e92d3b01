"""schedgen vs. the same work done by hand with python-control, on the same F-16 grid.

What it measures
----------------
The wall time of trim -> linearize -> model-following LQR PI design -> stability margins over an
altitude x airspeed grid of the built-in F-16 (``configs/f16.toml`` with its ``[grid]`` replaced by
the benchmark grid: altitude 0-40,000 ft, airspeed 200-900 ft/s, ``--grid N`` gives N x N,
default 40 x 40 = 1,600 points, the grid of the speed target; its per-point weight tuning
``[design.tune]`` is left out: both sides design with the fixed weights), done two ways:

* **schedgen**: ``pipeline.run(parse_config(text), tmp_path)``; stage times are
  ``result.timings`` (vectorized Newton trim on CasADi, AD linearization, batched CARE, batched
  frequency-domain margins). ``run`` also writes the HDF5 schedule ("write"), which has no
  python-control counterpart: it is listed on its own and not in the compared total.
* **python-control** (the way a user would do it without schedgen), point by point:
  a ``control.nlsys`` wrapping ``schedgen.models.load("f16").dynamics`` / ``output_function``
  evaluated with numpy values (a black-box model); ``control.find_operating_point`` for
  wings-level flight (vt, h, phi = p = q = r = 0 fixed; alpha, beta, theta, engine power and all
  four inputs free; vt, alpha, beta, p, q, r and power derivatives zero and flight-path angle 0,
  i.e. theta = alpha) from the generic guess alpha = theta = 0.1 rad, power 20 %, throttle 0.3,
  elevator -2 deg, aileron = rudder = 0; ``control.linearize`` (finite differences) at the
  operating point; the loop plants cut by hand; the extended system (integrators + first-order
  reference model) built with numpy and ``control.lqr``; then per input channel the loop broken
  at the plant input with the other loop(s) closed (``control.ss``, ``control.tf`` actuator lags
  tau = 0.0495 s, ``control.series``, ``control.feedback``), ``control.stability_margins`` and
  ``control.disk_margins`` (skew 0) on a 1000-point log grid 1e-3..1e3 rad/s; the same per measured
  state with the loop broken at the plant output (schedgen's output break point). schedgen also
  computes the all-loops-at-once (mu) disk margins at both break points, which python-control
  cannot without slycot: that work is in schedgen's time only. Design loops,
  weights, reference time constants and actuators are those of ``configs/f16.toml``.

A python-control point counts as trimmed when ``find_operating_point`` reports success and the
solution is inside the input limits and the model's data range (schedgen's feasibility rule);
only trimmed points are linearized, designed and analysed.

The python-control side is slow, so by default it runs on ``--subset`` points (default 25) spread
evenly over the grid (so they have about the grid's mix of trimmable and untrimmable points) and
each stage time is extrapolated as (time per subset point) x N; ``--full`` runs every point and
then nothing is extrapolated. Each side is run ``--repeat`` times (default 3; the machine may be
shared) and the best time of each stage is reported. BLAS runs single-threaded on both sides
unless ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` is set in the environment (the threads in use
are printed): a per-core comparison, not perturbed by BLAS thread contention on a busy machine.

How to read the output
----------------------
One row per stage: schedgen seconds, python-control seconds (``*`` = extrapolated), and the
speed-up (python-control time / schedgen time). Below it: how many points each side trimmed,
the largest trim-alpha difference where both trimmed, and the largest differences of the LQR
gains and of the input phase and disk margins where both designed, which checks that the two
sides did the same work (differences ~1e-6 come from python-control's finite-difference
linearization; disk margins also differ by python-control's fixed frequency grid).

Usage: ``python bench/vs_python_control.py [--grid N] [--subset K | --full] [--repeat R]``
from the repository root.
"""

from __future__ import annotations

import os

# One BLAS thread for both sides unless the environment says otherwise (set before numpy loads):
# on a shared 2-core machine, OpenBLAS threads on these tiny matrices contend and make the design
# and margins stages of *both* sides swing by up to 10x from run to run.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import control  # noqa: E402
import numpy as np  # noqa: E402

from _configs import f16_grid  # noqa: E402 - bench/ is on sys.path when run as a script
from schedgen import models  # noqa: E402
from schedgen.run import pipeline  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "f16.toml"
STAGES = ("trim", "linearize", "design", "margins")
OMEGA = np.logspace(-3, 3, 1000)  # disk-margin frequency grid, rad/s


def benchmark_config_text(n: int) -> str:
    """``configs/f16.toml`` with its [grid] replaced by the n x n benchmark grid, without its
    ``[design.tune]`` tables (python-control designs with the fixed weights; tuning has its own
    bench, bench/tune_speed.py) and without its ``[[simulate]]`` scenarios."""
    return f16_grid(n, airspeed=(200.0, 900.0))


# ----------------------------------------------------------------------------------------------
# schedgen side
# ----------------------------------------------------------------------------------------------


def run_schedgen(text: str, repeat: int, workers: int = 1):
    """Best stage times over ``repeat`` runs of pipeline.run, and the last result.

    ``best["wall"]`` is the whole ``pipeline.run`` call (chunking, workers, file write).
    """
    best: dict[str, float] = {}
    result = None
    for _ in range(repeat):
        cfg = pipeline.parse_config(text, base_dir=CONFIG.parent)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result = pipeline.run(cfg, Path(tmp) / "f16_bench.h5", workers=workers, simulate=False)
            wall = time.perf_counter() - t0
        for t in result.timings:
            best[t.stage] = min(best.get(t.stage, np.inf), t.seconds)
        best["wall"] = min(best.get("wall", np.inf), wall)
    return best, result, cfg


# ----------------------------------------------------------------------------------------------
# python-control side
# ----------------------------------------------------------------------------------------------


class PythonControlWorkflow:
    """The per-point workflow with python-control on the black-box F-16."""

    def __init__(self, cfg) -> None:
        m = models.load("f16", **cfg.model_parameters)  # xcg = 0.35, as in the config
        self.m = m
        f, h = m.dynamics, m.output_function

        def updfcn(t, x, u, params):
            return np.asarray(f(x, u)).ravel()

        def outfcn(t, x, u, params):
            return np.asarray(h(x, u)).ravel()

        self.sys = control.nlsys(updfcn, outfcn, states=m.states, inputs=m.inputs, outputs=m.outputs, name="f16")
        self.S = {n: i for i, n in enumerate(m.states)}
        self.U = {n: i for i, n in enumerate(m.inputs)}
        self.Y = {n: i for i, n in enumerate(m.outputs)}
        free = [self.S[n] for n in ("alpha", "beta", "theta", "pow")]
        self.fixed_states = [i for i in range(m.nx) if i not in free]
        self.zero_derivs = [self.S[n] for n in ("vt", "alpha", "beta", "p", "q", "r", "pow")]
        self.loops = cfg.design
        self.tau = {name: d.time_constant for name, d in cfg.margins.actuators.items()}
        self.skew = cfg.margins.disk_skew

    # -- trim ---------------------------------------------------------------------------------
    def trim(self, altitude: float, airspeed: float):
        """(x, u, converged, feasible, residual) of a wings-level trim from a generic guess."""
        S = self.S
        x0 = np.zeros(self.m.nx)
        x0[S["vt"]], x0[S["h"]] = airspeed, altitude
        x0[S["alpha"]] = x0[S["theta"]] = 0.1
        x0[S["pow"]] = 20.0
        u0 = np.array([0.3, -2.0, 0.0, 0.0])
        y0 = np.zeros(self.m.ny)  # only gamma = 0 is imposed
        op = control.find_operating_point(self.sys, x0, u0, y0, ix=self.fixed_states, iy=[self.Y["gamma"]],
                                          idx=self.zero_derivs, return_result=True)
        x, u = op.states, op.inputs
        xdot = self.sys._rhs(0.0, x, u)
        residual = float(np.abs(np.r_[xdot[self.zero_derivs], self.sys._out(0.0, x, u)[self.Y["gamma"]]]).max())
        converged = bool(op.result.success) and np.isfinite(residual)
        feasible = converged and self._inside_limits(x, u)
        return x, u, converged, feasible, residual

    def _inside_limits(self, x: np.ndarray, u: np.ndarray) -> bool:
        m = self.m
        y = self.sys._out(0.0, x, u)
        for name, (lo, hi) in m.input_limits.items():
            if not lo <= u[self.U[name]] <= hi:
                return False
        for name, (lo, hi) in m.validity.items():
            v = x[self.S[name]] if name in self.S else y[self.Y[name]]
            if not lo <= v <= hi:
                return False
        return True

    # -- linearize ----------------------------------------------------------------------------
    def linearize(self, x: np.ndarray, u: np.ndarray):
        return control.linearize(self.sys, x, u)

    # -- design -------------------------------------------------------------------------------
    def cut(self, lin, loop):
        si = [self.S[s] for s in loop.states]
        ui = [self.U[i] for i in loop.inputs]
        A_p = lin.A[np.ix_(si, si)]
        B_p = lin.B[np.ix_(si, ui)]
        C_p = np.zeros((len(loop.outputs), len(si)))
        D_p = np.zeros((len(loop.outputs), len(ui)))
        for k, name in enumerate(loop.outputs):
            if name in self.Y:
                C_p[k] = lin.C[self.Y[name], si]
                D_p[k] = lin.D[self.Y[name], ui]
            else:  # a regulated state
                C_p[k, loop.states.index(name)] = 1.0
        return A_p, B_p, C_p, D_p

    @staticmethod
    def lqr_pi(A_p, B_p, C_p, D_p, loop):
        """Model-following LQR PI on x~ = (e_yI, x_p, x_ref) with a first-order reference model."""
        p, n = C_p.shape
        m = B_p.shape[1]
        inv_tau = 1.0 / np.asarray(loop.reference.time_constants)
        A_ref, C_ref = -np.diag(inv_tau), np.eye(p)
        At = np.block([
            [np.zeros((p, p)), C_p, -C_ref],
            [np.zeros((n, p)), A_p, np.zeros((n, p))],
            [np.zeros((p, p)), np.zeros((p, n)), A_ref],
        ])
        Bt = np.vstack([D_p, B_p, np.zeros((p, m))])
        Q = np.zeros((2 * p + n, 2 * p + n))
        Q[:p, :p], Q[p:p + n, p:p + n], Q[p + n:, p + n:] = loop.Q_I, loop.Q_x, loop.Q_ref
        K, _, _ = control.lqr(At, Bt, Q, loop.R)
        return K[:, :p], K[:, p:p + n]  # K_I, K_Px (K_Pxref is not needed for the margins)

    # -- margins ------------------------------------------------------------------------------
    def margins(self, A_p, B_p, C_p, D_p, K_I, K_Px, loop):
        """Per input channel: (gm, pm, disk margin) broken at the plant input, other loops closed."""
        m, n = B_p.shape[1], A_p.shape[0]
        act = control.append(*[control.tf2ss(control.tf([1.0], [self.tau[i], 1.0])) for i in loop.inputs])
        p = C_p.shape[0]
        # the plant measures the states and the surface positions u_a (the regulated output's
        # feedthrough D_p sees the surface where it is, after the actuator)
        plant = control.ss(A_p, B_p, np.vstack([np.eye(n), np.zeros((m, n))]), np.vstack([np.zeros((n, m)), np.eye(m)]))
        # controller (x, u_a) -> u_c: d/dt e = C_p x + D_p u_a, u_c = -K_I e - K_Px x (reference at zero)
        ctrl = control.ss(np.zeros((p, p)), np.hstack([C_p, D_p]), -K_I, np.hstack([-K_Px, np.zeros((m, m))]))
        L = -control.series(act, plant, ctrl)  # negative-feedback loop at the plant input
        stable = bool(np.all(control.feedback(L, np.eye(m)).poles().real < 0))
        out = self._loop_at_a_time(L)
        # the same at the measured states (schedgen's output break point, the u_a path closed): L_O = -H K
        self._loop_at_a_time(-control.series(ctrl, act, plant), channels=n)
        return stable, out

    def _loop_at_a_time(self, L, channels=None):
        """(gm, pm, disk margin) of each of the first ``channels`` channels of ``L`` (default all)
        broken alone, the other loops closed."""
        q = L.ninputs
        out = []
        for i in range(q if channels is None else channels):
            if q == 1:
                Li = L
            else:
                others = np.eye(q)
                others[i, i] = 0.0
                Li = control.feedback(L, others)[i, i]
            gm, pm, *_ = control.stability_margins(Li)
            dm, _, _ = control.disk_margins(Li, OMEGA, skew=self.skew)
            out.append((gm, pm, float(dm)))
        return out


def run_python_control(wf: PythonControlWorkflow, points: list[tuple[float, float]], repeat: int):
    """Best stage times over ``repeat`` passes over ``points`` and the per-point results."""
    best = dict.fromkeys(STAGES, np.inf)
    n_warn = 0
    for _ in range(repeat):
        t = dict.fromkeys(STAGES, 0.0)
        res = []
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            for alt, spd in points:
                t0 = time.perf_counter()
                x, u, conv, feas, resid = wf.trim(alt, spd)
                t["trim"] += time.perf_counter() - t0
                r = {"x": x, "u": u, "converged": conv, "feasible": feas, "residual": resid, "loops": {}}
                res.append(r)
                if not feas:
                    continue
                t0 = time.perf_counter()
                lin = wf.linearize(x, u)
                t["linearize"] += time.perf_counter() - t0
                designs = []
                t0 = time.perf_counter()
                for loop in wf.loops:
                    plant = wf.cut(lin, loop)
                    designs.append((loop, plant, wf.lqr_pi(*plant, loop)))
                t["design"] += time.perf_counter() - t0
                t0 = time.perf_counter()
                for loop, plant, (K_I, K_Px) in designs:
                    stable, chans = wf.margins(*plant, K_I, K_Px, loop)
                    r["loops"][loop.name] = {"K_I": K_I, "K_Px": K_Px, "stable": stable, "channels": chans}
                t["margins"] += time.perf_counter() - t0
        n_warn = len(caught)
        for s in STAGES:
            best[s] = min(best[s], t[s])
    return best, res, n_warn


# ----------------------------------------------------------------------------------------------
# main
# ----------------------------------------------------------------------------------------------


def _speedup(x: float) -> str:
    return f"{x:.1f}x" if x < 10 else f"{x:.0f}x"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid", type=int, default=40, help="N for an N x N grid (default 40, the grid of the speed target)")
    ap.add_argument("--subset", type=int, default=25, help="python-control points, spread over the grid (default 25)")
    ap.add_argument("--full", action="store_true", help="run python-control on every grid point (no extrapolation)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per side; the best stage times are kept (default 3)")
    args = ap.parse_args()

    n_grid = args.grid
    N = n_grid * n_grid
    text = benchmark_config_text(n_grid)

    print(f"machine: {os.cpu_count()} CPUs, {platform.platform()}, {platform.processor() or platform.machine()}")
    threads = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS") if k in os.environ}
    print(f"python {platform.python_version()}, numpy {np.__version__}, python-control {control.__version__}, "
          f"BLAS threads: {threads or 'library default'}")
    print(f"grid: {n_grid} x {n_grid} = {N} points, altitude 0-40000 ft x airspeed 200-900 ft/s; "
          f"best of {args.repeat} runs per side\n")

    t_sg, result, cfg = run_schedgen(text, args.repeat)
    env = result.env
    alt, spd = env.axes[0][1], env.axes[1][1]
    grid_points = [(float(a), float(v)) for a in alt for v in spd]  # C order, altitude major

    if args.full or args.subset >= N:
        idx = list(range(N))
    else:
        idx = sorted(set(np.linspace(0, N - 1, max(1, args.subset)).round().astype(int).tolist()))
    wf = PythonControlWorkflow(cfg)
    t_pc, res_pc, n_warn = run_python_control(wf, [grid_points[k] for k in idx], args.repeat)
    scale = N / len(idx)
    extrapolated = scale != 1.0

    # -- table --------------------------------------------------------------------------------
    note = "*" if extrapolated else ""
    print(f"{'stage':<11}{'schedgen [s]':>14}{'python-control [s]':>21}{'speed-up':>11}")
    tot_sg = tot_pc = 0.0
    for s in STAGES:
        a, b = t_sg[s], t_pc[s] * scale
        tot_sg += a
        tot_pc += b
        print(f"{s:<11}{a:>14.4f}{b:>20.3f}{note:1}{_speedup(b / a):>11}")
    print(f"{'total':<11}{tot_sg:>14.4f}{tot_pc:>20.3f}{note:1}{_speedup(tot_pc / tot_sg):>11}")
    print(f"(schedgen also wrote the HDF5 schedule in {t_sg.get('write', float('nan')):.4f} s: not in the total; "
          "python-control has no counterpart)")
    n_workers = pipeline.default_workers()
    t_par, _, _ = run_schedgen(text, args.repeat, workers=n_workers)
    print(f"whole `schedgen run` wall time, file included: {t_sg['wall']:.4f} s on 1 worker "
          f"({_speedup(tot_pc / t_sg['wall'])}), {t_par['wall']:.4f} s on {n_workers} workers "
          f"({_speedup(tot_pc / t_par['wall'])} against python-control's {tot_pc:.3f} s on one core)")
    if extrapolated:
        print(f"* python-control ran {len(idx)} of {N} points spread over the grid; shown: time per point x {N} "
              "(--full runs all)")
    else:
        print(f"python-control ran all {N} points (nothing extrapolated)")

    # -- sanity checks ------------------------------------------------------------------------
    feas_sg = env.feasible.ravel() == 1
    sub_sg = feas_sg[idx]
    conv_pc = np.array([r["converged"] for r in res_pc])
    feas_pc = np.array([r["feasible"] for r in res_pc])
    print(f"\ntrimmed: schedgen {int(feas_sg.sum())}/{N} (on the python-control points: {int(sub_sg.sum())}/{len(idx)}); "
          f"python-control {int(feas_pc.sum())}/{len(idx)} "
          f"(find_operating_point converged at {int(conv_pc.sum())}, of which {int((conv_pc & ~feas_pc).sum())} "
          "outside input limits / data range)")
    ai = env.states.index("alpha")
    x_sg = env.x.reshape(N, -1)
    both = [j for j, k in enumerate(idx) if feas_pc[j] and feas_sg[k]]
    if both:
        d_alpha = max(abs(res_pc[j]["x"][wf.S["alpha"]] - x_sg[idx[j], ai]) for j in both)
        print(f"trim alpha, where both trimmed ({len(both)} points): max |difference| = {d_alpha:.2e} rad")
    only_sg = [idx[j] for j in range(len(idx)) if sub_sg[j] and not feas_pc[j]]
    only_pc = [idx[j] for j in range(len(idx)) if feas_pc[j] and not sub_sg[j]]
    for label, ks in (("schedgen only", only_sg), ("python-control only", only_pc)):
        for k in ks:
            j = idx.index(k)
            r = res_pc[j]
            why = env.reason.ravel()[k] or "feasible"
            print(f"  trimmed by {label}: point {k} (h {grid_points[k][0]:.0f} ft, vt {grid_points[k][1]:.0f} ft/s): "
                  f"python-control converged={r['converged']}, residual {r['residual']:.1e}, "
                  f"alpha {np.degrees(r['x'][wf.S['alpha']]):.1f} deg, throttle {r['u'][0]:.3f}; schedgen: {why}")
    for j, k in enumerate(idx):
        if not feas_pc[j] and not sub_sg[j]:
            r = res_pc[j]
            print(f"  trimmed by neither: point {k} (h {grid_points[k][0]:.0f} ft, vt {grid_points[k][1]:.0f} ft/s): "
                  f"python-control converged={r['converged']}, residual {r['residual']:.1e}, "
                  f"throttle {r['u'][0]:.3f}; schedgen: {env.reason.ravel()[k]}")
    for li, loop in enumerate(cfg.design):
        d = result.designs[li].result
        mr = result.margins[li]
        dk = dpm = ddm = 0.0
        unstable = 0
        count = 0
        for j in both:
            k = idx[j]
            pc = res_pc[j]["loops"].get(loop.name)
            if pc is None or not d.designed[k]:
                continue
            count += 1
            Kpc = np.hstack([pc["K_I"], pc["K_Px"]])
            Ksg = np.hstack([d.K_I[k], d.K_Px[k]])
            dk = max(dk, float(np.abs(Kpc - Ksg).max() / np.abs(Ksg).max()))
            unstable += not pc["stable"]
            for c, (_gm, pm, dm) in enumerate(pc["channels"]):
                dpm = max(dpm, abs(abs(pm) - abs(mr.input_pm_deg[k, c])))
                ddm = max(ddm, abs(dm - mr.input_disk_margin[k, c]) / mr.input_disk_margin[k, c])
        print(f"loop {loop.name!r} ({count} points designed by both): LQR gains max rel. diff {dk:.1e}; "
              f"input phase margin max |diff| {dpm:.2e} deg; input disk margin max rel. diff {ddm:.1e}; "
              f"python-control closed loops unstable: {unstable}")
    if n_warn:
        print(f"python-control emitted {n_warn} warning(s) in the last pass")


if __name__ == "__main__":
    main()

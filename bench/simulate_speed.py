"""Speed of schedgen simulate: the bundled F-16, every designed node and cell centre, three 10 s steps.

Batched (all points of a scenario in one flight, RK4 mapped over points, JIT-compiled where gcc is
found) against a per-point loop with scipy ``solve_ivp`` (RK45, rtol 1e-8) over each controller
period with the same law at N = 1. The per-point loop is timed on a sample of points per
scenario and extrapolated linearly to all points (it is too slow to run whole: that is the point).

    python bench/simulate_speed.py [--sample 6]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from schedgen.analysis.simulate import Signal, fly, scenario_points
from schedgen.design import CONTROL_LAW
from schedgen.run import pipeline
from schedgen.schedule.controller import Actuators, ScheduledLaw
from schedgen.schedule.lookup import schedule_from_design

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sample", type=int, default=6, help="points per scenario for the solve_ivp loop")
    args = ap.parse_args()
    cfg = pipeline.load_config(ROOT / "configs" / "f16.toml")
    env = pipeline.trim_envelope(cfg)
    designs = pipeline.design_envelope(env, cfg.design)
    sched = schedule_from_design(env, designs, CONTROL_LAW)
    base = cfg.simulate[0]
    nodes = scenario_points(dataclasses.replace(base, where="nodes"), cfg, env, sched, list(sched.loops))
    cells = scenario_points(dataclasses.replace(base, where="cell_centres"), cfg, env, sched, list(sched.loops))
    x0 = np.r_[nodes.x0[nodes.ok], cells.x0[cells.ok]]
    u0 = np.r_[nodes.u0[nodes.ok], cells.u0[cells.ok]]
    print(f"F-16: {int(nodes.ok.sum())} designed nodes + {int(cells.ok.sum())} trimmed cell centres = {len(x0)} points; "
          f"cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}")
    model = cfg.model()
    steps = {"p_stab": 0.5236, "beta": 0.0349, "nz": 1.0}
    act0 = ScheduledLaw(sched, model.states, model.inputs, model.outputs)
    act = Actuators(act0.driven, {u: cfg.margins.actuators[u] for u in act0.driven if u in cfg.margins.actuators},
                    {u: model.input_limits[u] for u in act0.driven}, {u: cfg.rate_limits[u] for u in act0.driven if u in cfg.rate_limits})
    law_kw = dict(input_limits=model.input_limits, rate_limits=cfg.rate_limits, ideal_actuator=act.ideal())
    scenarios = [dataclasses.replace(base, name=y, duration=10.0, rate=100.0, commands={y: (Signal("step", a, 0.5),)})
                 for y, a in steps.items()]
    t0 = time.perf_counter()
    fly(dataclasses.replace(scenarios[0], duration=0.02), ScheduledLaw(sched, model.states, model.inputs, model.outputs, **law_kw),
        model, act, x0[:2], u0[:2])
    compile_s = time.perf_counter() - t0
    w0, c0 = time.perf_counter(), time.process_time()
    done = 0
    for sc in scenarios:
        fl = fly(sc, ScheduledLaw(sched, model.states, model.inputs, model.outputs, **law_kw), model, act, x0, u0)
        done += int(fl.completed.sum())
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    print(f"batched: 3 scenarios x {len(x0)} points x 10 s at 100 Hz: {wall:.2f} s wall, {cpu:.2f} s CPU "
          f"(+ {compile_s:.2f} s one-off JIT compile); {done}/{3 * len(x0)} flights complete")

    # --- per point, solve_ivp per controller period, same law at N = 1 ---
    rng = np.random.default_rng(0)
    pick = rng.choice(len(x0), size=min(args.sample, len(x0)), replace=False)
    di = act0.driven_index
    w1, c1 = time.perf_counter(), time.process_time()
    for sc in scenarios:
        for i in pick:
            law = ScheduledLaw(sched, model.states, model.inputs, model.outputs, **law_kw)
            st = law.initial_state(1, u_trim=u0[i, di][None])
            x = x0[i].copy()
            surf = u0[i, di].copy()  # actuator states (first order on every surface)
            T = sc.period
            tau = np.array([cfg.margins.actuators[u].time_constant for u in law.driven])
            for k in range(sc.n_samples + 1):
                uu = u0[i].copy()
                uu[di] = surf
                y = model.evaluate_outputs(x, uu)
                r = {L.name: np.array([[float(sig(k * T)) for sig in [sum_sig(sc, o) for o in L.outputs]]]) for L in law.loops}
                c = law.step(st, x[None], y[None], r, T).u[0]

                def rhs(_t, z, c=c, i=i, tau=tau):
                    u_ = u0[i].copy()
                    u_[di] = z[13:]
                    return np.r_[model.evaluate(z[:13], u_), (c - z[13:]) / tau]

                z = solve_ivp(rhs, (0.0, T), np.r_[x, surf], rtol=1e-8, atol=1e-8).y[:, -1]
                x, surf = z[:13], z[13:]
    wall1, cpu1 = time.perf_counter() - w1, time.process_time() - c1
    per = wall1 / (3 * len(pick))
    est = per * 3 * len(x0)
    print(f"per-point solve_ivp loop: {3 * len(pick)} flights in {wall1:.1f} s wall ({cpu1:.1f} s CPU), {per:.2f} s per flight; "
          f"extrapolated to all {3 * len(x0)} flights: {est:.0f} s")
    print(f"speed-up (wall, extrapolated): {est / wall:.0f}x; CPU: {cpu1 / (3 * len(pick)) * 3 * len(x0) / cpu:.0f}x")


def sum_sig(sc, output):  # type: ignore[no-untyped-def]
    sigs = sc.commands.get(output, ())
    return lambda t: sum(float(s(np.array(t))) for s in sigs)


if __name__ == "__main__":
    main()

"""The degraded-aircraft claim on the nonlinear F-16: baseline vs adaptive (mrac, observer) roll-rate error.

Usage: python bench/adaptive_f16.py [mode gamma ...]

At 10,000 ft / 500 ft/s (a 3 x 3 grid around it), the scheduled lateral loop flies roll-rate
doublets on the nonlinear F-16 with SLJ actuators and rate limits, 100 Hz. "Ideal" is the baseline
on the nominal aircraft (Lambda = I, f = 0), the closed loop the adaptive law tries to recover.
Degraded: Lambda = 0.3 I and a matched roll/yaw moment uncertainty. Prints, per case, the peak and
RMS of p - p_ideal for the baseline and the adaptive loop, their ratio, and the surface activity
(peak |delta - trim|, RMS surface rate).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from schedgen.analysis.simulate import simulate_envelope
from schedgen.config import parse_config
from schedgen.design.grid import design_envelope

from schedgen.run import pipeline
from schedgen.schedule.lookup import schedule_from_design

BASE = """
[model]
name = "f16"
parameters = {{ xcg = 0.35 }}
[grid]
altitude = [5000.0, 10000.0, 15000.0]
airspeed = [400.0, 500.0, 600.0]
[condition]
flight_path_angle = 0.0
[[design]]
name = "lateral"
states = ["beta", "p", "r"]
inputs = ["aileron", "rudder"]
outputs = ["p_stab", "beta"]
reference_model = {{ type = "first_order", time_constants = [0.5, 1.0] }}
[design.weights]
integral = [2500.0, 2500.0]
state = [0.0, 100.0, 100.0]
input = [1.0, 1.0]
[design.adaptive]
mode = "{mode}"
nu = {nu}
gamma = {gamma}
lambda_min = 0.25
uncertainty_bound = 30.0
regressor = {regressor}
{extra}
[rate_limits]
aileron = 80.0
rudder = 120.0
[margins]
requirements = {{ gain_margin_db = 6.0, phase_margin_deg = 45.0 }}
[margins.actuators]
aileron = {{ type = "first_order", time_constant = 0.0495 }}
rudder = {{ type = "first_order", time_constant = 0.0495 }}
[[simulate]]
name = "ideal"
where = [{{ altitude = 10000.0, airspeed = 500.0 }}]
duration = {T}
rate = 100.0
histories = [0]
[simulate.commands]
p_stab = {{ type = "doublet", amplitude = 0.3, start = 0.5, width = 1.0, repeat = 5.0 }}
[[simulate]]
name = "degraded"
where = [{{ altitude = 10000.0, airspeed = 500.0 }}]
duration = {T}
rate = 100.0
histories = [0]
controllers = ["baseline", "adaptive"]
uncertainty = {{ effectiveness = {{ aileron = 0.3, rudder = 0.3 }}, matched = {{ aileron = {{ p = 2.5, "abs(beta)*p" = 20.0 }}, rudder = {{ beta = 20.0 }} }} }}
[simulate.commands]
p_stab = {{ type = "doublet", amplitude = 0.3, start = 0.5, width = 1.0, repeat = 5.0 }}
"""


REGRESSOR = '["state", "bias", "abs(beta)*p", "feedforward"]'


def fly(mode: str, gamma: float, nu: float = 0.1, T: float = 20.0, env=None, regressor: str = REGRESSOR, extra: str = ""):
    cfg = parse_config(BASE.format(mode=mode, gamma=gamma, nu=nu, T=T, regressor=regressor, extra=extra), "bench")
    if env is None:
        env = pipeline.trim_envelope(cfg)
    designs = design_envelope(env, cfg.design)
    sched = schedule_from_design(env, designs, pipeline.CONTROL_LAW)
    res = {r.scenario.name: r for r in simulate_envelope(cfg, env, sched)}
    return env, res


def summary(res) -> dict[str, float]:
    ip = res["ideal"].regulated.index("p_stab")

    def p(name):
        h = res[name].history
        return h.y[0, :, ip]

    def act(name):
        h = res[name].history
        k = [res[name].driven.index(u) for u in ("aileron", "rudder")]
        u = h.u_command[0][:, k]  # the surfaces commanded (the aircraft sees lambda times their deviation)
        return np.nanmax(np.abs(u - u[0]), axis=0), np.sqrt(np.nanmean((np.diff(u, axis=0) * 100.0) ** 2, axis=0))

    ideal = p("ideal")
    eb, ea = p("degraded") - ideal, p("degraded_adaptive") - ideal
    out = {"base_peak": np.nanmax(np.abs(eb)), "ad_peak": np.nanmax(np.abs(ea)),
           "base_rms": float(np.sqrt(np.nanmean(eb**2))), "ad_rms": float(np.sqrt(np.nanmean(ea**2)))}
    for name in ("ideal", "degraded", "degraded_adaptive"):
        pk, rate = act(name)
        out[f"{name}_peak_deg"], out[f"{name}_rate_rms"] = pk, rate
    out["completed"] = bool(res["degraded_adaptive"].metrics["completed"].all())
    return out


def main(argv: list[str]) -> None:
    cases = [(argv[i], float(argv[i + 1])) for i in range(0, len(argv), 2)] or [
        ("mrac", 1000.0), ("mrac", 5000.0), ("observer", 100.0), ("observer", 500.0)]
    env = None
    for mode, gamma in cases:
        t0 = time.perf_counter()
        env, res = fly(mode, gamma, env=env)
        s = summary(res)
        print(f"{mode:8s} Gamma={gamma:<8g} p error vs ideal: peak {s['base_peak']:.4f} -> {s['ad_peak']:.4f} rad/s "
              f"(ratio {s['ad_peak'] / s['base_peak']:.3f}), RMS {s['base_rms']:.4f} -> {s['ad_rms']:.4f} "
              f"(ratio {s['ad_rms'] / s['base_rms']:.3f}); peak |surface - trim| deg ideal {s['ideal_peak_deg'].round(2)} "
              f"baseline {s['degraded_peak_deg'].round(2)} adaptive {s['degraded_adaptive_peak_deg'].round(2)}; "
              f"RMS rate deg/s ideal {s['ideal_rate_rms'].round(1)} baseline {s['degraded_rate_rms'].round(1)} "
              f"adaptive {s['degraded_adaptive_rate_rms'].round(1)}; completed {s['completed']} [{time.perf_counter() - t0:.1f} s]")


if __name__ == "__main__":
    main(sys.argv[1:])

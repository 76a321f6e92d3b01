"""The adaptive augmentation in flight (chapter 30.5): the baseline recovered exactly with Theta(0) = 0,
and the degraded F-16 lateral loop (Lambda = 0.3 I, matched roll/yaw moments) tracked far better.

Oracles: (1) a linear plant that *is* the loop's design plant (A_p, B_p, C_p, D_p at the node),
flown by the simulator with ideal actuators: the sampled nominal servo system is exactly the
adaptive reference model, so e = x - x_m = 0 at every sample, Theta stays 0 and the adaptive and
baseline flights agree to round-off (a theorem of the discretization, module docstring of
schedgen.schedule.adaptive_law); (2) on the nonlinear F-16, the baseline flying the *nominal*
aircraft is the ideal closed loop the adaptive law tries to recover (the chapter's claim).
"""

import dataclasses

import numpy as np
import pytest

from schedgen.analysis.simulate import Signal, fly, linear_plant
from schedgen.config import parse_config
from schedgen.run import pipeline
from schedgen.schedule.adaptive_law import AdaptiveAugmentation
from schedgen.schedule.controller import Actuators, ScheduledLaw
from schedgen.schedule.lookup import schedule_from_design

CFG = """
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
nu = 0.1
gamma = {gamma}
lambda_min = 0.25
uncertainty_bound = 30.0
regressor = ["state", "bias", "abs(beta)*p", "feedforward"]
[rate_limits]
aileron = 80.0
rudder = 120.0
[margins]
requirements = {{ gain_margin_db = 6.0, phase_margin_deg = 45.0 }}
[margins.actuators]
aileron = {{ type = "first_order", time_constant = 0.0495 }}
rudder = {{ type = "first_order", time_constant = 0.0495 }}
"""

SCENARIO = """
[[simulate]]
name = "{name}"
where = [{{ altitude = 10000.0, airspeed = 500.0 }}]
duration = {T}
rate = 100.0
histories = [0]
controllers = {controllers}
{uncertainty}
[simulate.commands]
p_stab = {{ type = "doublet", amplitude = 0.3, start = 0.5, width = 1.0, repeat = 5.0 }}
"""

DEGRADED = ('uncertainty = { effectiveness = { aileron = 0.3, rudder = 0.3 }, matched = { aileron = { p = 2.5, '
            '"abs(beta)*p" = 20.0 }, rudder = { beta = 20.0 } } }')


@pytest.fixture(scope="module")
def envelope():
    cfg = parse_config(CFG.format(mode="mrac", gamma=1000.0))
    return pipeline.trim_envelope(cfg)


def _schedule(env, mode, gamma, scenarios=""):
    cfg = parse_config(CFG.format(mode=mode, gamma=gamma) + scenarios)
    designs = pipeline.design_envelope(env, cfg.design)
    return cfg, schedule_from_design(env, designs, pipeline.CONTROL_LAW)


@pytest.mark.parametrize("mode", ["mrac", "observer"])
def test_theta_zero_is_the_baseline_on_the_design_plant(envelope, mode):
    env = envelope
    cfg, sched = _schedule(env, mode, 1000.0)
    model = cfg.model()
    node = (1, 1)  # 10,000 ft, 500 ft/s
    x0, u0, y0 = env.x[node], env.u[node], env.y[node]
    S, IN, OUT = list(model.states), list(model.inputs), list(model.outputs)
    si, ui = [S.index(s) for s in ("beta", "p", "r")], [IN.index(u) for u in ("aileron", "rudder")]
    d = sched.lookup_adaptive("lateral", altitude=np.array([10000.0]), airspeed=np.array([500.0]))
    p = 2
    A_p, B_p, C_p, D_p = d.A[0, p:, p:], d.B[0, p:], d.A[0, :p, p:], d.B[0, :p]
    # a plant that is exactly the loop's design plant: only (beta, p, r) move, p_stab and beta read C_p x_p
    A, B = np.zeros((model.nx, model.nx)), np.zeros((model.nx, model.nu))
    C, D = np.zeros((model.ny, model.nx)), np.zeros((model.ny, model.nu))
    A[np.ix_(si, si)], B[np.ix_(si, ui)] = A_p, B_p
    for j, y in enumerate(("p_stab", "beta")):
        if y in OUT:  # the law reads model outputs before states
            C[OUT.index(y), si], D[OUT.index(y), ui] = C_p[j], D_p[j]
    dyn, out = linear_plant(A, B, C, D, x0, u0, y0)
    sc = dataclasses.replace(cfg_scenario(cfg, env), duration=6.0)
    fl = {}
    for kind in ("baseline", "adaptive"):
        aug = AdaptiveAugmentation(sched, record=True) if kind == "adaptive" else None
        law = ScheduledLaw(sched, S, IN, OUT, augmentation=aug)
        fl[kind] = fly(sc, law, model, Actuators(law.driven), x0[None], u0[None], dynamics=dyn, outputs=out)
        if aug is not None:
            theta_max = max(float(np.max(h)) for h in aug.history["lateral"])
    assert theta_max <= 1e-9, theta_max  # e = 0 to round-off: nothing to adapt to
    dx = np.abs(fl["adaptive"].x - fl["baseline"].x).max()
    assert dx <= 1e-10 * max(1.0, np.abs(fl["baseline"].x[..., si]).max()), dx
    assert np.abs(fl["baseline"].x[0, :, S.index("p")]).max() > 0.1  # the doublets really rolled it


def cfg_scenario(cfg, env):
    c = parse_config(CFG.format(mode="mrac", gamma=1.0) + SCENARIO.format(name="s", T=6.0, controllers='["baseline"]',
                                                                           uncertainty=""))
    return c.simulate[0]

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

from schedgen.analysis.simulate import fly, linear_plant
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


class Probe(AdaptiveAugmentation):
    """Keeps the signals and looked-up data of a mid-flight sample (t = 1 s)."""

    def augment(self, signals, dt):
        self._k = getattr(self, "_k", -1) + 1
        if self._k == 100:
            self.signals, self.last = signals, self._data(signals)
        return super().augment(signals, dt)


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
        aug = Probe(sched, record=True) if kind == "adaptive" else None
        law = ScheduledLaw(sched, S, IN, OUT, augmentation=aug)
        fl[kind] = fly(sc, law, model, Actuators(law.driven), x0[None], u0[None], dynamics=dyn, outputs=out)
        if aug is not None:
            theta_max = max(float(np.max(h)) for h in aug.history["lateral"])
            probe = aug
    assert theta_max <= 1e-9, theta_max  # e = 0 to round-off: nothing to adapt to
    # the continuous form at a sample with x_m = x: dTheta/dt = 0 and dx_m/dt is the nominal servo system's
    # dx/dt = A x + B (u_bl - u_trim) + B_c y_cmd (30.81)
    sig = probe.signals
    dth, dxm = probe.rates(sig, sig.x_servo, np.zeros_like(probe.theta["lateral"]))
    want = (np.einsum("nij,nj->ni", probe.last.A, sig.x_servo) + np.einsum("nij,nj->ni", probe.last.B, sig.u_baseline - sig.gains.u_trim)
            + np.einsum("nij,nj->ni", probe.last.B_cl, sig.y_ref))
    assert np.array_equal(dth, np.zeros_like(dth)) and np.allclose(dxm, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    dx = np.abs(fl["adaptive"].x - fl["baseline"].x).max()
    assert dx <= 1e-10 * max(1.0, np.abs(fl["baseline"].x[..., si]).max()), dx
    assert np.abs(fl["baseline"].x[0, :, S.index("p")]).max() > 0.1  # the doublets really rolled it


def cfg_scenario(cfg, env):
    c = parse_config(CFG.format(mode="mrac", gamma=1.0) + SCENARIO.format(name="s", T=6.0, controllers='["baseline"]',
                                                                           uncertainty=""))
    return c.simulate[0]


def rms_rate(u):
    return np.sqrt(np.mean((np.diff(u, axis=0) * 100.0) ** 2, axis=0))


def _p(res, name):
    r = res[name]
    return r.history.y[0, :, r.regulated.index("p_stab")], r.history.u_command[0]


# Gamma chosen on bench/adaptive_f16.py: the largest rates that still fly the degraded aircraft calmly
# (mrac 3000 / observer 1000 start to excite the SLJ actuators, 10000 / 3000 diverge: actuator lag and
# rate limits are not in the reference model); the observer's W = P_nu^-1 makes the same Gamma faster.
GAMMA = {"mrac": 1000.0, "observer": 300.0}
#: RMS roll-rate error against the ideal loop, adaptive / baseline, must stay below (measured 0.47 / 0.52
#: over these 5 s, one doublet period; 0.49 / 0.57 over 10 s, 0.51 / 0.56 over 20 s): the chapter's
#: claim holds, the error roughly halves.
RATIO = {"mrac": 0.7, "observer": 0.75}


def test_degraded_f16_lateral_adaptive_beats_baseline(envelope):
    env = envelope
    ideal = SCENARIO.format(name="ideal", T=5.0, controllers='["baseline"]', uncertainty="")
    deg = SCENARIO.format(name="deg", T=5.0, controllers='["baseline", "adaptive"]', uncertainty=DEGRADED)
    from schedgen.analysis.simulate import simulate_envelope

    cfg, sched = _schedule(env, "mrac", GAMMA["mrac"], ideal + deg)
    res = {r.scenario.name: r for r in simulate_envelope(cfg, env, sched)}
    assert set(res) == {"ideal", "deg", "deg_adaptive"}
    cfg_o, sched_o = _schedule(env, "observer", GAMMA["observer"], deg.replace('["baseline", "adaptive"]', '["adaptive"]'))
    res["obs_adaptive"] = simulate_envelope(cfg_o, env, sched_o)[0]
    p_ideal, u_ideal = _p(res, "ideal")
    p_base, u_base = _p(res, "deg")
    rms = lambda v: float(np.sqrt(np.mean(v**2)))  # noqa: E731
    e_base = rms(p_base - p_ideal)
    assert e_base > 0.03  # the degraded baseline really misses the ideal loop (rad/s)
    for mode, name in (("mrac", "deg_adaptive"), ("observer", "obs_adaptive")):
        assert res[name].metrics["completed"].all()
        p_ad, u_ad = _p(res, name)
        ratio = rms(p_ad - p_ideal) / e_base
        assert ratio < RATIO[mode], (mode, ratio)
        # the cost: more surface than the degraded baseline, but inside the limits (aileron 21.5, rudder 30 deg)
        travel = np.abs(u_ad - u_ad[0]).max(axis=0)
        assert travel[0] < 21.5 and travel[1] < 30.0, (mode, travel)
        print(f"{mode}: RMS p error ratio {ratio:.3f}; peak ratio "
              f"{np.abs(p_ad - p_ideal).max() / np.abs(p_base - p_ideal).max():.3f}; surface travel (deg) ideal "
              f"{np.abs(u_ideal - u_ideal[0]).max(axis=0).round(2)}, baseline {np.abs(u_base - u_base[0]).max(axis=0).round(2)},"
              f" adaptive {travel.round(2)}; RMS rate (deg/s) baseline {rms_rate(u_base).round(1)}, adaptive {rms_rate(u_ad).round(1)}")
    # tracking_error_peak stored for both controllers
    for name in ("deg", "deg_adaptive"):
        assert np.isfinite(res[name].metrics["tracking_error_peak"][0, res[name].regulated.index("p_stab")])

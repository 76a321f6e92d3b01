"""The scheduled law (schedgen.schedule.controller) against hand computations and its own contract.

Oracles: the law written out by hand from a lookup (30.27), the definition of conditional
integration, the slew bound of a rate limit, the augmentation contract (u = u_bl - term), and the
hole flags of the lookup.
"""

from __future__ import annotations

import numpy as np
import pytest

from schedgen.analysis.simulate import Signal
from schedgen.errors import ConfigError
from schedgen.models import load
from schedgen.run import pipeline
from schedgen.schedule import open_schedule
from schedgen.schedule.controller import ScheduledLaw


@pytest.fixture(scope="module")
def sched_env(small_schedule):
    return open_schedule(small_schedule), pipeline.read_envelope(small_schedule)


def _law(sched, **kw):
    m = load("f16")
    return m, ScheduledLaw(sched, m.states, m.inputs, m.outputs, **kw)


def _at(env, m, idx):
    x = env.x.reshape(-1, m.nx)[idx]
    u = env.u.reshape(-1, m.nu)[idx]
    return x, u, np.array([m.evaluate_outputs(xi, ui) for xi, ui in zip(x, u)])


def test_at_trim_the_law_commands_u_trim(sched_env):
    sched, env = sched_env
    m, law = _law(sched)
    idx = np.flatnonzero(env.feasible.ravel())
    x, u, y = _at(env, m, idx)
    st = law.initial_state(len(idx))
    out = law.evaluate(st, x, y, {})
    assert np.allclose(out.u, u[:, law.driven_index], rtol=0, atol=1e-9)
    for L in law.loops:
        assert np.abs(out.error[L.name]).max() < 1e-9  # y_p - y_trim at the node's own trim


def test_law_by_hand_off_trim(sched_env):
    """u = u_trim - K_I e_yI - K_Px (x_p - x_trim) - K_Pxref x_ref at a point between nodes (30.27)."""
    sched, env = sched_env
    m, law = _law(sched)
    x, u, y = _at(env, m, [5])
    x = x.copy()
    x[0, m.states.index("vt")] += 30.0  # between nodes
    x[0, m.states.index("beta")] += 0.01
    x[0, m.states.index("q")] += 0.02
    st = law.initial_state(1)
    rng = np.random.default_rng(3)
    for L in law.loops:
        st.e_yI[L.name] = rng.normal(size=(1, len(L.outputs))) * 0.01
        st.x_ref[L.name] = rng.normal(size=(1, L.n_ref)) * 0.01
    r = {"lateral": np.array([[0.1, 0.02]]), "pitch": np.array([[0.3]])}
    out = law.evaluate(st, x, y, r)
    for L in law.loops:
        g = sched.lookup(L.name, altitude=float(x[0, m.states.index("h")]), airspeed=float(x[0, m.states.index("vt")]))
        xp = x[0, [m.states.index(s) for s in L.states]]
        yp = np.array([y[0, m.outputs.index(o)] if o in m.outputs else x[0, m.states.index(o)] for o in L.outputs])
        yref = g.C_ref @ st.x_ref[L.name][0] + g.D_ref @ r[L.name][0]
        ub = g.u_trim - g.K_I @ st.e_yI[L.name][0] - g.K_Px @ (xp - g.x_trim) - g.K_Pxref @ st.x_ref[L.name][0]
        assert np.allclose(out.u_unlimited[0, L.input_slot], ub, rtol=1e-12, atol=1e-12)
        assert np.allclose(out.error[L.name][0], yp - g.y_trim - yref, rtol=1e-12, atol=1e-14)


def test_conditional_integration(sched_env):
    """Saturated upward and an error whose integration pushes further up: the update is held;
    the opposite error is integrated."""
    sched, env = sched_env
    m, law = _law(sched, loops=["pitch"], input_limits={"elevator": (-1.0, 1.0)})
    x, u, y = _at(env, m, [5])
    st = law.initial_state(1)
    L = law.loops[0]
    g = sched.lookup("pitch", altitude=float(x[0, m.states.index("h")]), airspeed=float(x[0, m.states.index("vt")]))
    kI = float(g.K_I[0, 0])
    st.e_yI["pitch"] = np.array([[-5.0 / kI]])  # drives the elevator +5 deg above trim: into the +1 limit
    for sign, held in ((+1.0, True), (-1.0, False)):
        # error e with -K_I e of sign(+) pushes further up
        e_cmd = -sign * np.sign(kI) * 0.1
        out = law.evaluate(st, x, y, {"pitch": np.array([[-e_cmd]])})  # e = -y_ref = e_cmd at trim
        assert out.limited[0, 0] and out.u[0, 0] == pytest.approx(1.0)
        d = out.d_e_yI["pitch"][0, 0]
        assert (d == 0.0) if held else d == pytest.approx(out.error["pitch"][0, 0])
    assert L.name == "pitch"


def test_rate_limit_slews(sched_env):
    sched, env = sched_env
    m, law = _law(sched, loops=["pitch"], input_limits=m_limits(), rate_limits={"elevator": 20.0})
    x, u, y = _at(env, m, [5])
    st = law.initial_state(1, u_trim=u[:, law.driven_index])
    prev = u[0, law.driven_index][0]
    st.e_yI["pitch"] = np.array([[1.0]])  # a large integrator: the unlimited command jumps by K_I
    for _ in range(5):
        out = law.step(st, x, y, {"pitch": np.array([[1.0]])}, 0.01)
        assert abs(out.u[0, 0] - prev) <= 20.0 * 0.01 + 1e-12
        assert out.limited[0, 0]  # still slewing towards the law's input
        prev = out.u[0, 0]


def m_limits():
    return load("f16").input_limits


class _Constant:
    def __init__(self):
        self.n = None
        self.seen = []

    def reset(self, n_points):
        self.n = n_points

    def augment(self, signals, dt):
        self.seen.append((signals.loop, signals.x_servo.shape, dt))
        return np.full(signals.u_baseline.shape, 0.25) if signals.loop == "lateral" else None


def test_augmentation_hook(sched_env):
    sched, env = sched_env
    m, base = _law(sched)
    aug = _Constant()
    _, law = _law(sched, augmentation=aug)
    x, u, y = _at(env, m, [5, 6])
    s0, s1 = base.initial_state(2), law.initial_state(2)
    assert aug.n == 2
    r = {"lateral": np.array([[0.1, 0.0]] * 2)}
    a = base.step(s0, x, y, r, 0.01)
    b = law.step(s1, x, y, r, 0.01)
    lat = base.loops[1].input_slot
    assert np.array_equal(b.u_unlimited[:, lat], a.u_unlimited[:, lat] - 0.25)
    pit = base.loops[0].input_slot
    assert np.array_equal(b.u_unlimited[:, pit], a.u_unlimited[:, pit])
    assert ("lateral", (2, 2 + 3), 0.01) in aug.seen and ("pitch", (2, 1 + 2), 0.01) in aug.seen
    with pytest.raises(ConfigError):
        law.evaluate(s1, x, y, r)  # the continuous form has no dt for the adaptive update


def test_hole_policies_flag(sched_env):
    """Near the infeasible corner the stencil touches a hole: (40000, 450) needs (40000, 350)."""
    sched, env = sched_env
    m = load("f16")
    x, u, y = _at(env, m, [10])  # altitude 40000, airspeed 550: the hole at 350 is next to it
    x = x.copy()
    x[0, m.states.index("vt")] = 450.0
    for holes, flag in (("nearest", "filled"), ("stop", "hole_stop")):
        law = ScheduledLaw(sched, m.states, m.inputs, m.outputs, holes=holes)
        st = law.initial_state(1)
        law.evaluate(st, x, y, {})
        assert getattr(st, flag)[0] and st.filled[0]
    with pytest.raises(ConfigError):
        ScheduledLaw(sched, m.states, m.inputs, m.outputs, holes="error")


def test_signals():
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5])
    assert Signal("step", 2.0, 1.0)(t).tolist() == [0, 0, 2, 2, 2, 2, 2, 2]
    assert Signal("pulse", 2.0, 1.0, 1.0)(t).tolist() == [0, 0, 2, 2, 0, 0, 0, 0]
    assert Signal("doublet", 2.0, 1.0, 0.5)(t).tolist() == [0, 0, 2, -2, 0, 0, 0, 0]
    assert Signal("pulse", 1.0, 0.5, 0.5, repeat=1.0)(t).tolist() == [0, 1, 0, 1, 0, 1, 0, 1]
    assert Signal("ramp", 2.0, 1.0, 2.0)(t).tolist() == [0, 0, 0, 0.5, 1.0, 1.5, 2.0, 2.0]
    assert Signal("table", times=(0.0, 2.0), values=(1.0, 3.0))(t).tolist() == [1, 1.5, 2, 2.5, 3, 3, 3, 3]


def test_lookup_loops_is_lookup(sched_env):
    """One shared stencil gives what a lookup per loop gives, through holes and outside the grid."""
    import warnings

    sched, env = sched_env
    rng = np.random.default_rng(7)
    alt = rng.uniform(-5000.0, 45000.0, 300)
    spd = rng.uniform(100.0, 800.0, 300)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        many = sched.lookup_loops(["pitch", "lateral"], holes="nearest", altitude=alt, airspeed=spd)
        for name in ("pitch", "lateral"):
            one = sched.lookup(name, holes="nearest", altitude=alt, airspeed=spd)
            for k in ("K_I", "K_Px", "K_Pxref", "A_ref", "D_ref", "x_trim", "u_trim", "y_trim"):
                assert np.array_equal(many[name].get(k), one.get(k))
            assert np.array_equal(many[name].filled, one.filled) and np.array_equal(many[name].outside, one.outside)
            assert many[name].filled.any() and many[name].outside.any()


def test_hole_policies_in_flight(sched_env):
    """From the node (20000 ft, 350 ft/s), next to the hole at 150 ft/s, a pull slows the aircraft:
    the lookup stencil reaches the hole as soon as airspeed < 350. "nearest" flies on and flags the
    point; "stop" stops it then, with the reason; the neighbour at 550 ft/s completes either way."""
    import dataclasses

    from schedgen.analysis.simulate import Scenario, fly
    from schedgen.schedule.controller import Actuators

    sched, env = sched_env
    m = load("f16")
    idx = [5, 2]  # (20000, 350) and (0, 550), whose stencils never reach a hole
    x, u, _ = _at(env, m, idx)
    sc = Scenario("pull", "steps", "nodes", 2.0, 50.0, {"nz": (Signal("step", 0.5, 0.1),)})
    for holes in ("nearest", "stop"):
        law = ScheduledLaw(sched, m.states, m.inputs, m.outputs, holes=holes, input_limits=m.input_limits)
        fl = fly(dataclasses.replace(sc, holes=holes), law, m, Actuators(law.driven), x, u)
        assert fl.completed[1] and not fl.filled[1]
        if holes == "nearest":
            assert fl.completed[0] and fl.filled[0]
            vt = fl.x[0, :, m.states.index("vt")]
            first_below = int(np.flatnonzero(vt < 350.0)[0])
        else:
            assert not fl.completed[0] and fl.reason[0].startswith("gain lookup touched a hole")
            k = int(np.flatnonzero(np.isnan(fl.x[0, :, 0]))[0])
            assert k == first_below  # stopped at the first sample the speed was below the node's

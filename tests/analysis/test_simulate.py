"""simulate: the batched flight against independent oracles, trim hold, file layout and bad input.

Oracles:
* one point's sampled-data closed loop written again here (lookups via ``Schedule.lookup``, the
  law by hand, ``scipy.linalg.expm`` for the reference model, ``solve_ivp`` RK45 at rtol 1e-10 per
  controller period) against :func:`fly` (RK4, h = 5 ms): states agree to 1e-6 of their
  excursion (RK4's global error at h = 5 ms on the F-16's fastest closed-loop modes, ~10 rad/s,
  is ~1e-8 relative; 1e-6 leaves margin without hiding a wrong sign, gain or hold, which are OUT(1));
* the linear plant from ``/linear`` at a node, flown by :func:`fly` with ``nearest`` lookups
  (constant gains), against python-control's ``forced_response`` of the closed loop assembled here
  from the stored design matrices and ``control.c2d`` (exact ZOH): regulated outputs agree to 1e-6
  of the command amplitude (RK4 at h = T/4 against the exact discretization);
* :func:`zoh` against ``scipy.linalg.expm`` (1e-13);
* zero command from trim: the aircraft stays at trim (bound stated in the test).
"""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest
import scipy.linalg
from conftest import LATERAL_LOOP, PITCH_LOOP
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from schedgen.analysis.simulate import Signal, fly, linear_plant
from schedgen.cli import app
from schedgen.run import pipeline
from schedgen.schedule import open_schedule
from schedgen.schedule.controller import Actuators, ScheduledLaw, zoh

runner = CliRunner()

GRID = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = [10000.0, 20000.0]
airspeed = [300.0, 400.0, 500.0]
[condition]
flight_path_angle = 0.0
"""

LOOPS = PITCH_LOOP + LATERAL_LOOP + """
[margins.actuators]
elevator = { type = "first_order", time_constant = 0.0495 }
"""

SCENARIOS = """
[rate_limits]
elevator = 60.0

[[simulate]]
name = "roll"
where = "nodes"
duration = 2.0
rate = 50.0
[simulate.commands]
p_stab = { type = "step", amplitude = 0.2, start = 0.1 }
[simulate.requirements]
rise_time_ratio = 1.5

[[simulate]]
name = "pull"
where = [{ altitude = 15000.0, airspeed = 450.0 }]
duration = 1.0
rate = 50.0
histories = [0]
[simulate.commands]
nz = { type = "doublet", amplitude = 0.3, start = 0.1, width = 0.3 }
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    cfg_path = d / "cfg.toml"
    cfg_path.write_text(GRID + LOOPS + SCENARIOS)
    cfg = pipeline.load_config(cfg_path)
    env = pipeline.trim_envelope(cfg)
    path = d / "sched.h5"
    pipeline.write_trim(env, path)
    pipeline.write_design(path, env, pipeline.design_envelope(env, cfg.design), cfg.text)
    return cfg, env, path


@pytest.fixture(scope="module")
def simulated(built, tmp_path_factory):
    """``built`` flown by ``schedgen simulate`` (every scenario, one extra history): (file, output)."""
    import shutil

    p = tmp_path_factory.mktemp("simulated") / "s.h5"
    shutil.copy(built[2], p)
    res = runner.invoke(app, ["simulate", str(p), "--histories", "altitude=20000,airspeed=500"])
    assert res.exit_code == 0, res.output  # without --strict a requirement miss (roll) is reported, not an error
    return p, res.output


def _scenario(cfg, name, **kw):
    sc = next(s for s in cfg.simulate if s.name == name)
    return dataclasses.replace(sc, **kw)


def test_zoh_matches_expm():
    rng = np.random.default_rng(1)
    for n, p, T in ((1, 1, 0.01), (3, 2, 0.05), (4, 2, 2.0)):
        A = rng.normal(size=(n, n)) * 3 - 2 * np.eye(n)
        B = rng.normal(size=(n, p))
        M = np.zeros((n + p, n + p))
        M[:n, :n], M[:n, n:] = A * T, B * T
        E = scipy.linalg.expm(M)
        Phi, Gam = zoh(A, B, T)
        assert np.allclose(Phi, E[:n, :n], rtol=0, atol=1e-13 * np.abs(E).max())
        assert np.allclose(Gam, E[:n, n:], rtol=0, atol=1e-13 * np.abs(E).max())


def test_one_point_against_solve_ivp(built):
    """The law written again, sampled at 50 Hz, the plant by solve_ivp per period (actuator on the elevator)."""
    cfg, env, path = built
    sched = open_schedule(path)
    model = cfg.model()
    node = (1, 1)  # altitude 20000, airspeed 400
    x0, u0 = env.x[node].copy(), env.u[node].copy()
    T, K, tau = 0.02, 40, 0.0495
    cmd = {"p_stab": 0.2, "beta": 0.0, "nz": 0.3}
    start = 0.1
    # --- the oracle ---
    S, IN, OUT = model.states, model.inputs, model.outputs
    loops = {n: sched.loop(n) for n in sched.loops}
    eI = {n: np.zeros(len(L.outputs)) for n, L in loops.items()}
    xr = {n: np.zeros(len(L.ref_states)) for n, L in loops.items()}
    iel = IN.index("elevator")
    z = np.r_[x0, u0[iel]]  # aircraft + elevator actuator state
    held = u0.copy()
    traj = [x0.copy()]
    prev = u0.copy()
    for k in range(K):
        t = k * T
        x = z[:13]
        u_now = prev.copy()
        u_now[iel] = z[13]
        y = model.evaluate_outputs(x, u_now)
        c = u0.copy()
        for n, L in loops.items():
            g = sched.lookup(n, altitude=float(x[S.index("h")]), airspeed=float(x[S.index("vt")]))
            r = np.array([cmd[o] if t >= start else 0.0 for o in L.outputs])
            yp = np.array([y[OUT.index(o)] if o in OUT else x[S.index(o)] for o in L.outputs])
            xp = np.array([x[S.index(s)] for s in L.states])
            yref = g.C_ref @ xr[n] + g.D_ref @ r
            e = yp - g.y_trim - yref
            u = g.u_trim - g.K_I @ eI[n] - g.K_Px @ (xp - g.x_trim) - g.K_Pxref @ xr[n]
            for j, name in enumerate(L.inputs):
                c[IN.index(name)] = u[j]
            eI[n] = eI[n] + T * e
            nr = len(L.ref_states)
            M = np.zeros((nr + len(r), nr + len(r)))
            M[:nr, :nr], M[:nr, nr:] = g.A_ref * T, g.B_ref * T
            E = scipy.linalg.expm(M)
            xr[n] = E[:nr, :nr] @ xr[n] + E[:nr, nr:] @ r
        held = c.copy()

        def rhs(_t, zz, held=held):
            uu = held.copy()
            uu[iel] = zz[13]
            return np.r_[model.evaluate(zz[:13], uu), (held[iel] - zz[13]) / tau]

        z = solve_ivp(rhs, (0, T), z, rtol=1e-10, atol=1e-10, method="RK45").y[:, -1]
        prev = held
        traj.append(z[:13].copy())
    oracle = np.array(traj)
    # --- the code under test ---
    sc = dataclasses.replace(_scenario(cfg, "roll"), duration=K * T, commands={
        "p_stab": (Signal("step", 0.2, start),), "nz": (Signal("step", 0.3, start),)})
    law = ScheduledLaw(sched, S, IN, OUT, input_limits=model.input_limits, ideal_actuator={"elevator": False})
    act = Actuators(law.driven, {"elevator": cfg.margins.actuators["elevator"]}, {u: model.input_limits[u] for u in law.driven}, {})
    fl = fly(sc, law, model, act, x0[None], u0[None])
    assert fl.completed[0]
    scale = np.abs(oracle - x0).max(axis=0) + 1e-9
    err = np.abs(fl.x[0] - oracle).max(axis=0)
    assert (err <= 1e-6 * scale + 1e-12).all(), dict(zip(S, err / scale))
    assert np.abs(oracle[:, S.index("p")]).max() > 0.1  # the roll command really moved the aircraft


def test_linear_plant_against_python_control(built):
    control = pytest.importorskip("control")
    cfg, env, path = built
    sched = open_schedule(path)
    model = cfg.model()
    node = (0, 1)
    x0, u0, y0 = env.x[node], env.u[node], env.y[node]
    A, B, C, D = env.A[node], env.B[node], env.C[node], env.D[node]
    T, K = 0.02, 60
    amp = {"nz": 0.2, "p_stab": 0.1, "beta": 0.02}
    sc = dataclasses.replace(_scenario(cfg, "roll"), duration=K * T, method="nearest",
                             commands={y: (Signal("step", a, 0.0),) for y, a in amp.items()})
    dyn, out = linear_plant(A, B, C, D, x0, u0, y0)
    law = ScheduledLaw(sched, model.states, model.inputs, model.outputs, method="nearest")
    fl = fly(sc, law, model, Actuators(law.driven), x0[None], u0[None], dynamics=dyn, outputs=out)
    # --- oracle: closed loop assembled from the stored design matrices, python-control ---
    S, IN, OUT = model.states, model.inputs, model.outputs
    plant = control.c2d(control.ss(A, B, C, D), T, "zoh")
    Pa, Pb, Pc, Pd = (np.asarray(m) for m in (plant.A, plant.B, plant.C, plant.D))
    # closed-loop state (dx, q = per loop (e_yI, x_ref), u_prev): the sensors read y = C dx + D u_prev,
    # the surfaces held over the last period (the sampled-data convention of fly)
    nq = sum(len(sched.loop(n).outputs) + len(sched.loop(n).ref_states) for n in sched.loops)
    n = 13 + nq + 4
    Acl, Bcl = np.zeros((n, n)), np.zeros((n, 3))
    Kq = np.zeros((4, n))  # du_k = Kq @ state_k
    at, ri = 13, 0
    loops = []
    for name in sched.loops:
        L = sched.loop(name)
        g = sched.lookup(name, method="nearest", altitude=float(x0[S.index("h")]), airspeed=float(x0[S.index("vt")]))
        p, nr = len(L.outputs), len(L.ref_states)
        ie, ix = slice(at, at + p), slice(at + p, at + p + nr)
        sx = [S.index(s) for s in L.states]
        for j, uname in enumerate(L.inputs):
            iu = IN.index(uname)
            Kq[iu, ie] = -g.K_I[j]
            Kq[iu, sx] = -g.K_Px[j]
            Kq[iu, ix] = -g.K_Pxref[j]
        loops.append((L, g, ie, ix, slice(ri, ri + p)))
        at += p + nr
        ri += p
    iu = slice(13 + nq, n)
    Acl[:13, :13] = Pa
    Acl[:13] += Pb @ Kq
    Acl[iu] = Kq
    Ccl, Dcl = [], []
    for L, g, ie, ix, rs in loops:
        p, nr = len(L.outputs), len(L.ref_states)
        Sy = np.zeros((p, len(OUT) + 13))  # regulated outputs are model outputs or states
        for j, o in enumerate(L.outputs):
            Sy[j, OUT.index(o) if o in OUT else len(OUT) + S.index(o)] = 1.0
        Call = np.zeros((len(OUT) + 13, n))
        Call[:len(OUT), :13], Call[:len(OUT), iu], Call[len(OUT):, :13] = C, D, np.eye(13)
        Cy = Sy @ Call  # y_p deviation in closed-loop states
        Acl[ie] = np.eye(n)[ie] + T * Cy
        Acl[ie, ix] -= T * g.C_ref
        Bcl[ie, rs] = -T * g.D_ref
        M = np.zeros((nr + p, nr + p))
        M[:nr, :nr], M[:nr, nr:] = g.A_ref * T, g.B_ref * T
        E = scipy.linalg.expm(M)
        Acl[ix, ix] = E[:nr, :nr]
        Bcl[ix, rs] = E[:nr, nr:]
        Ccl.append(Cy)
        Dcl.append(np.zeros((p, 3)))
    sys = control.ss(Acl, Bcl, np.vstack(Ccl), np.vstack(Dcl), T)
    regs = [o for L, *_ in loops for o in L.outputs]
    r = np.tile(np.array([amp[o] for o in regs])[:, None], (1, K + 1))
    resp = control.forced_response(sys, T=np.arange(K + 1) * T, U=r)
    yo = np.asarray(resp.outputs)
    for j, o in enumerate(regs):
        ours = fl.y[0, :, j]
        assert np.abs(ours - yo[j]).max() <= 1e-6 * amp[o], o
    assert np.abs(yo[regs.index("nz")]).max() > 0.02  # the loop responded (slowly: the shipped nz weights)


def test_zero_command_stays_at_trim(built):
    """Trims are solved to 1e-8 residual accelerations: over 4 s the drift is bounded by
    ~residual t^2 / 2 ~ 1e-7 (unit/s^2 -> unit), amplified by no more than the slow open modes
    (phugoid, spiral); bound 1e-5 in every state's unit and no surface moves more than 1e-6 deg."""
    cfg, env, path = built
    sched = open_schedule(path)
    model = cfg.model()
    flat = env.x.reshape(-1, 13)
    sc = dataclasses.replace(_scenario(cfg, "roll"), duration=4.0, commands={})
    law = ScheduledLaw(sched, model.states, model.inputs, model.outputs, input_limits=model.input_limits)
    x0, u0 = flat, env.u.reshape(-1, 4)
    fl = fly(sc, law, model, Actuators(law.driven, {}, {u: model.input_limits[u] for u in law.driven}, {}), x0, u0)
    assert fl.completed.all()
    ignore = [model.states.index(s) for s in ("north", "east", "psi")]  # positions grow along the flight path
    drift = np.abs(fl.x - x0[:, None, :])
    drift[..., ignore] = 0.0
    drift[..., model.states.index("h")] /= 1.0
    assert drift.max() <= 1e-5, drift.max(axis=(0, 1))
    assert np.abs(fl.u - u0[:, None, :]).max() <= 1e-6


def test_jit_flies_as_the_virtual_machine(built, monkeypatch):
    """The suite flies on CasADi's virtual machine (conftest: SCHEDGEN_NO_JIT=1, a JIT compile costs
    more than its small flights); the JIT-compiled RK4 (gcc -O1, the same expression graph) flies the
    same: every state within 1e-9 of its range over 1 s of roll steps at the six nodes (measured:
    identical to the bit; the bound leaves room for another compiler's rounding)."""
    from schedgen.analysis.simulate.integrate import jit_available

    cfg, env, path = built
    sched = open_schedule(path)
    model = cfg.model()
    sc = dataclasses.replace(_scenario(cfg, "roll"), duration=1.0)
    law = ScheduledLaw(sched, model.states, model.inputs, model.outputs, input_limits=model.input_limits)
    act = Actuators(law.driven, {}, {u: model.input_limits[u] for u in law.driven}, {})
    x0, u0 = env.x.reshape(-1, 13), env.u.reshape(-1, 4)
    monkeypatch.setenv("SCHEDGEN_NO_JIT", "0")
    if not jit_available():
        pytest.skip("no C compiler: the JIT is not used")
    jit = fly(sc, law, model, act, x0, u0)
    monkeypatch.setenv("SCHEDGEN_NO_JIT", "1")
    vm = fly(sc, law, model, act, x0, u0)
    assert jit.completed.all() and vm.completed.all()
    scale = np.ptp(vm.x, axis=(0, 1)) + np.abs(vm.x).max(axis=(0, 1)) * 1e-6
    print(f"\nJIT vs VM: largest state difference {(np.abs(jit.x - vm.x).max(axis=(0, 1)) / scale).max():.2g} of its range")
    assert (np.abs(jit.x - vm.x).max(axis=(0, 1)) <= 1e-9 * scale).all()
    assert np.abs(vm.x[:, :, model.states.index("p")]).max() > 0.05  # it rolled


def test_cli_writes_simulation(simulated):
    p, output = simulated
    assert "simulate 'roll'" in output and "simulate 'pull'" in output
    xr = pytest.importorskip("xarray")
    ds = xr.open_dataset(p, engine="h5netcdf", group="simulation/roll")
    assert ds["rise_time"].dims == ("altitude", "airspeed", "regulated_output")
    assert ds["completed"].dtype == np.int8 and int(ds["completed"].sum()) == 6
    rt = ds["rise_time"].sel(regulated_output="p_stab").values
    assert np.isfinite(rt).sum() >= 4 and (rt[np.isfinite(rt)] > 0).all()  # slow at 300 ft/s: not within 1.9 s
    # first-order reference, tau = 0.5 s: 10-90 % rise time tau ln 9 (sampled at 50 Hz, interpolated)
    rr = ds["reference_rise_time"].sel(regulated_output="p_stab").values
    assert np.allclose(rr, 0.5 * np.log(9.0), atol=2e-3)
    assert ds["state_max"].dims == ("altitude", "airspeed", "state")
    ds2 = xr.open_dataset(p, engine="h5netcdf", group="simulation/pull")
    assert ds2["overshoot"].dims == ("point", "regulated_output") and "altitude" in ds2.coords
    h = xr.open_dataset(p, engine="h5netcdf", group="simulation/pull/history")
    assert h["y"].dims == ("history_point", "time", "regulated_output") and h.sizes["time"] == 51
    h = xr.open_dataset(p, engine="h5netcdf", group="simulation/roll/history")
    assert list(h["history_point"].values) == [5]  # (20000, 500): C order index 1 * 3 + 2
    bad = []

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            # CF: a real unit in `units`, or `element_units` for arrays whose elements differ in unit
            if not ({"units", "element_units"} & set(obj.attrs)) or "long_name" not in obj.attrs:
                bad.append(name)
            if not obj.is_scale and any(len(dim) == 0 for dim in obj.dims):
                bad.append(name)

    with h5py.File(p) as f:
        assert f["simulation/roll/rise_time"].attrs["units"] == "s"
        f["simulation"].visititems(visit)
    assert bad == []  # every dataset: units (or element_units), long_name and a dimension scale on every axis


BAD = [
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\n[simulate.commands]\nfoo={type='step',amplitude=1.0}\n",
     "unknown output 'foo'"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\n[simulate.commands]\nny={type='step',amplitude=1.0}\n",
     "not regulated by any loop"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=0.0\nrate=50.0\n", "duration: got 0.0"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=-5.0\n", "rate: got -5.0"),
    ("[[simulate]]\nname='a'\nwhere=[{altitude=5000.0, airspeed=400.0}]\nduration=1.0\nrate=50.0\n", "outside the grid"),
    ("[[simulate]]\nname='a'\nwhere='everywhere'\nduration=1.0\nrate=50.0\n", "where: got 'everywhere'"),
]


@pytest.mark.parametrize("text,needle", BAD)
def test_bad_input_one_line_file_untouched(built, tmp_path, text, needle):
    import shutil

    cfg, env, path = built
    p = tmp_path / "s.h5"
    shutil.copy(path, p)
    before = p.read_bytes()
    c = tmp_path / "bad.toml"
    c.write_text(text)
    res = runner.invoke(app, ["simulate", str(p), "--config", str(c)])
    assert res.exit_code == 1
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], res.output
    assert p.read_bytes() == before
    with pytest.raises(Exception):  # noqa: B017 - the same text in a whole config fails parsing too
        pipeline.parse_config(GRID + LOOPS + text)


def test_without_design_one_line(built, tmp_path):
    cfg, env, path = built
    p = tmp_path / "trim.h5"
    pipeline.write_trim(env, p)
    before = p.read_bytes()
    res = runner.invoke(app, ["simulate", str(p)])
    assert res.exit_code == 1 and res.output.count("\n") == 1 and "/design" in res.output
    assert p.read_bytes() == before


def test_metrics_of_a_known_second_order_response():
    """Underdamped unit-DC-gain second-order step response (zeta = 0.4, w = 3 rad/s) sampled at
    1 kHz: overshoot exp(-zeta pi / sqrt(1 - zeta^2)) (exact), 2 % settling time = the last root of
    |y - A| = 0.02 A of the analytic response (brentq; within one 1 ms sample), zero steady-state
    error, first-order reference rise time tau ln 9."""
    from scipy.optimize import brentq

    from schedgen.analysis.simulate.metrics import _window_metrics

    z, w, tau, A = 0.4, 3.0, 0.5, 2.0
    t = np.arange(0, 20.0001, 0.001)
    wd = w * np.sqrt(1 - z * z)
    y = A * (1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t)))
    yr = A * (1 - np.exp(-t / tau))
    M = _window_metrics(t, y[None], yr[None], (y - yr)[None], 0.0, np.inf, A)
    assert M["overshoot"][0] == pytest.approx(np.exp(-z * np.pi / np.sqrt(1 - z * z)), rel=1e-4)
    assert M["reference_rise_time"][0] == pytest.approx(tau * np.log(9.0), abs=1e-5)
    def band(tt):
        return abs(A * np.exp(-z * w * tt) * (np.cos(wd * tt) + z / np.sqrt(1 - z * z) * np.sin(wd * tt))) - 0.02 * A

    fine = np.linspace(0.0, 20.0, 200001)
    f = np.array([band(v) for v in fine])
    k = np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:]))[-1]
    t_settle = brentq(band, fine[k], fine[k + 1])
    assert M["settling_time"][0] == pytest.approx(t_settle, abs=1.001e-3)
    assert abs(M["steady_state_error"][0]) < 1e-6
    assert M["tracking_error_peak"][0] == pytest.approx(np.abs(y - yr).max() / A)


MORE_BAD = [
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\n[simulate.commands]\n"
     "nz={type='pulse',amplitude=1.0,width=0.5,repeat=0.2}\n", "repeat: got 0.2"),
    ("[[simulate]]\nname='a'\ntype='manoeuvre'\nwhere='nodes'\nduration=1.0\nrate=50.0\n", "a manoeuvre starts from one point"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\n[simulate.inputs]\n"
     "elevator={type='step',amplitude=1.0}\n", "driven by a loop"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\nspeed=2\n", "speed: unknown key"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\n[[simulate]]\nname='a'\nwhere='nodes'\n"
     "duration=1.0\nrate=50.0\n", "already used"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=0.01\nrate=50.0\n", "less than one controller period"),
    ("[rate_limits]\nflaps=3.0\n", "rate_limits.flaps: unknown input"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\nscheduling={airspeed='mach'}\n",
     "the law reads airspeed from 'mach'"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\nscheduling={airspeed='speed'}\n",
     "scheduling.airspeed: got 'speed'"),
    ("[rate_limits]\nelevator=-3.0\n", "rate_limits.elevator: got -3.0"),
    ("[[simulate]]\nname='a'\nwhere='nodes'\nduration=1.0\nrate=50.0\n[simulate.commands]\n"
     "nz={type='step',amplitude=1.0,start=-1.0}\n", "start: got -1.0"),
]


@pytest.mark.parametrize("text,needle", MORE_BAD)
def test_more_bad_config(built, tmp_path, text, needle):
    _bad(built, tmp_path, text, needle)


def _bad(built, tmp_path, text, needle):
    import shutil

    cfg, env, path = built
    p = tmp_path / "s.h5"
    shutil.copy(path, p)
    before = p.read_bytes()
    c = tmp_path / "bad.toml"
    c.write_text(text)
    res = runner.invoke(app, ["simulate", str(p), "--config", str(c)])
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert res.exit_code == 1 and len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], res.output
    assert p.read_bytes() == before


@pytest.mark.parametrize("args,needle,code", [
    (["--histories", "altitude=1,airspeed=400"], "outside the grid", 1),
    (["--histories", "speed=3"], "expected a point index", 2),  # malformed: a usage error
    (["--histories", "99"], "point 99 does not exist", 1),
    (["--scenario", "nope"], "--scenario 'nope' unknown", 1),
])
def test_bad_cli_options(built, tmp_path, args, needle, code):
    import shutil

    cfg, env, path = built
    p = tmp_path / "s.h5"
    shutil.copy(path, p)
    before = p.read_bytes()
    res = runner.invoke(app, ["simulate", str(p), *args])
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert res.exit_code == code and len(lines) == 1 and needle in lines[0], res.output
    assert p.read_bytes() == before


def test_run_flies_and_plots(tmp_path):
    """schedgen run with [[simulate]]: /simulation in the one written file, failures listed, plots drawn."""
    text = GRID + LOOPS + """
[[simulate]]
name = "pitch"
where = "cell_centres"
duration = 0.6
rate = 50.0
histories = [0]
[simulate.commands]
nz = { type = "step", amplitude = 0.5, start = 0.1 }
[simulate.requirements]
tracking_error = 0.1
"""
    c = tmp_path / "c.toml"
    c.write_text(text)
    out = tmp_path / "r.h5"
    res = runner.invoke(app, ["run", str(c), "-o", str(out), "-j", "1"])
    assert res.exit_code == 0, res.output
    assert "simulate 'pitch' (cell_centres" in res.output and "FAIL [altitude 15000, airspeed 350]" in res.output
    with h5py.File(out) as f:
        assert f["simulation/pitch/completed"].shape == (2,)
        assert len(f["simulation/pitch/failures"]) == 2  # the slow nz loop misses 0.1
    pytest.importorskip("matplotlib")
    from schedgen.export.plot import plot_schedule

    with h5py.File(out, "r+") as f:  # the margin map, the costliest figure, is not what is tested here
        del f["margins"]
    names = [p.name for p in plot_schedule(out, tmp_path / "png", loops=["pitch"])]  # one loop: half the figures
    assert "simulation_pitch_maps.png" in names and "simulation_pitch_point0.png" in names
    assert (tmp_path / "png" / "simulation_pitch_point0.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_continuous_form_against_python_control(built):
    """The continuous law (evaluate without dt) closing the linear plant, integrated by solve_ivp,
    against python-control's forced_response of the continuous closed loop assembled here:
    regulated outputs agree to 1e-6 of the command (solve_ivp at rtol 1e-10)."""
    control = pytest.importorskip("control")
    cfg, env, path = built
    sched = open_schedule(path)
    model = cfg.model()
    node = (0, 1)
    x0, u0, y0 = env.x[node], env.u[node], env.y[node]
    A, B, C, D = env.A[node], env.B[node], env.C[node], env.D[node]
    S, OUT = model.states, model.outputs
    law = ScheduledLaw(sched, S, model.inputs, OUT, method="nearest")
    amp = {"pitch": np.array([[0.2]]), "lateral": np.array([[0.1, 0.02]])}
    sizes = [(L.name, len(L.outputs), L.n_ref) for L in law.loops]
    nq = sum(p + r for _, p, r in sizes)

    def unpack(w):
        st = law.initial_state(1)
        at = 13
        for name, p, r in sizes:
            st.e_yI[name] = w[None, at:at + p]
            st.x_ref[name] = w[None, at + p:at + p + r]
            at += p + r
        return st

    def rhs(_t, w):
        st = unpack(w)
        x = x0 + w[:13]
        y_guess = (y0 + C @ w[:13])[None]  # u does not depend on y: evaluate, then measure with u
        u_d = law.evaluate(st, x[None], y_guess, amp).u[0]
        u = u0.copy()
        u[law.driven_index] = u_d
        out = law.evaluate(st, x[None], (y0 + C @ w[:13] + D @ (u - u0))[None], amp)
        d = [A @ w[:13] + B @ (u - u0)]
        for name, _p, _r in sizes:
            d += [out.d_e_yI[name][0], out.d_x_ref[name][0]]
        return np.concatenate(d)

    t = np.linspace(0, 1.5, 76)
    sol = solve_ivp(rhs, (0, 1.5), np.zeros(13 + nq), t_eval=t, rtol=1e-10, atol=1e-12)
    # --- python-control: the closed loop from the stored design matrices ---
    n = 13 + nq
    Acl, Bcl = np.zeros((n, n)), np.zeros((n, 3))
    Kq = np.zeros((4, n))
    rows, at, ri = [], 13, 0
    for name, p, r in sizes:
        L = sched.loop(name)
        g = sched.lookup(name, method="nearest", altitude=float(x0[S.index("h")]), airspeed=float(x0[S.index("vt")]))
        for j, uname in enumerate(L.inputs):
            iu = model.inputs.index(uname)
            Kq[iu, at:at + p] = -g.K_I[j]
            Kq[iu, [S.index(s) for s in L.states]] = -g.K_Px[j]
            Kq[iu, at + p:at + p + r] = -g.K_Pxref[j]
        rows.append((L, g, at, p, r, ri))
        at += p + r
        ri += p
    Acl[:13] = np.c_[A, np.zeros((13, nq))] + B @ Kq
    Cys = []
    for L, g, at, p, r, ri in rows:
        Sy = np.zeros((p, len(OUT) + 13))
        for j, o in enumerate(L.outputs):
            Sy[j, OUT.index(o) if o in OUT else len(OUT) + S.index(o)] = 1.0
        Cy = Sy @ np.r_[np.c_[C, np.zeros((len(OUT), nq))] + D @ Kq, np.eye(13, n)]
        Acl[at:at + p] = Cy
        Acl[at:at + p, at + p:at + p + r] -= g.C_ref
        Bcl[at:at + p, ri:ri + p] = -g.D_ref
        Acl[at + p:at + p + r, at + p:at + p + r] = g.A_ref
        Bcl[at + p:at + p + r, ri:ri + p] = g.B_ref
        Cys.append(Cy)
    sys = control.ss(Acl, Bcl, np.vstack(Cys), np.zeros((3, 3)))
    r = np.array([0.2, 0.1, 0.02])
    resp = control.forced_response(sys, T=t, U=np.tile(r[:, None], (1, t.size)))
    ours = np.vstack(Cys) @ sol.y
    for j in range(3):
        assert np.abs(ours[j] - np.asarray(resp.outputs)[j]).max() <= 1e-6 * r[j]


def test_departures_stop_one_point_not_the_others(built):
    """A linear plant with one mode e^{50 t} (on 'north', outside every loop): the point started at
    equilibrium completes, the point started 1 ft off diverges; the reason names the state, and the
    stop is the first 50 Hz sample after e^{50 t} passes 1e9 (t = ln(1e9) / 50)."""
    cfg, env, path = built
    sched = open_schedule(path)
    model = cfg.model()
    x0, u0, y0 = env.x[0, 1], env.u[0, 1], env.y[0, 1]
    A = np.zeros((13, 13))
    A[model.states.index("north"), model.states.index("north")] = 50.0
    dyn, out = linear_plant(A, np.zeros((13, 4)), np.zeros((7, 13)), np.zeros((7, 4)), x0, u0, y0)
    x_start = np.array([x0, x0])
    x_start[1, model.states.index("north")] += 1.0  # starts off its equilibrium: e^{50 t} growth
    sc = dataclasses.replace(_scenario(cfg, "roll"), duration=1.0, commands={})
    law = ScheduledLaw(sched, model.states, model.inputs, model.outputs)
    fl = fly(sc, law, model, Actuators(law.driven), x_start, np.array([u0, u0]), dynamics=dyn, outputs=out)
    assert fl.completed.tolist() == [True, False]
    assert fl.reason[1].startswith("diverged: north") and np.isnan(fl.x[1, -1]).all()
    t_hit = np.log(1e9) / 50.0
    assert abs(fl.stop_time[1] - t_hit) <= 0.03  # the first 50 Hz sample after e^{50 t} passes 1e9


def test_alpha_beyond_the_data_stops_with_the_reason(built):
    cfg, env, path = built
    sched = open_schedule(path)
    model = cfg.model()
    sc = dataclasses.replace(_scenario(cfg, "roll"), duration=3.0, commands={"nz": (Signal("step", 8.0, 0.1),)})
    law = ScheduledLaw(sched, model.states, model.inputs, model.outputs, input_limits=model.input_limits)
    fl = fly(sc, law, model, Actuators(law.driven, {}, {u: model.input_limits[u] for u in law.driven}, {}),
             env.x[0, :1], env.u[0, :1])  # 10000 ft, 300 ft/s: +8 g is far past the stall
    assert not fl.completed[0]
    assert fl.reason[0].startswith("left the model's data range: alpha") and "above" in fl.reason[0]
    k = int(np.flatnonzero(np.isnan(fl.x[0, :, 0]))[0])
    assert np.degrees(np.nanmax(fl.x[0, :k, 1])) <= 45.0 + 0.01 * 55.0  # stopped within the 1 % slack


def test_too_long_a_flight_is_a_config_error():
    with pytest.raises(Exception, match="controller samples"):
        pipeline.parse_config(GRID + LOOPS + "[[simulate]]\nname='a'\nwhere='nodes'\nduration=1e6\nrate=100.0\n")


def test_scenario_option_keeps_the_others(simulated, tmp_path):
    import shutil

    p = tmp_path / "s.h5"
    shutil.copy(simulated[0], p)  # every scenario flown
    res = runner.invoke(app, ["simulate", str(p), "--scenario", "pull"])
    assert res.exit_code == 0 and "simulate 'roll'" not in res.output
    with h5py.File(p) as f:
        assert set(f["simulation"]) == {"roll", "pull"} and f["simulation"].attrs["scenarios"] == "roll,pull"


def test_shipped_configs_parse_with_their_scenarios():
    """configs/f16.toml flies roll, sideslip and nz steps at nodes and cell centres and a manoeuvre,
    with the issue's requirements (not loosened), and the README's config block is valid."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    cfg = pipeline.load_config(root / "configs" / "f16.toml")
    kinds = {(next(iter(s.commands)) if s.kind == "steps" else "manoeuvre", s.where if isinstance(s.where, str) else "points")
             for s in cfg.simulate}
    for y in ("p_stab", "beta", "nz"):
        assert {(y, "nodes"), (y, "cell_centres")} <= kinds
    assert ("manoeuvre", "points") in kinds
    for s in cfg.simulate:
        if s.kind == "steps":
            assert (s.requirements.rise_time_ratio, s.requirements.tracking_error) == (1.5, 0.2)
    readme = (root / "README.md").read_text()
    block = re.search(r"## The config file.*?```toml\n(.*?)```", readme, re.S).group(1)
    parsed = pipeline.parse_config(block, base_dir=root / "configs")
    assert parsed.simulate[0].name == "roll" and parsed.rate_limits == {"elevator": 60.0}


def test_cli_strict_exit_code(built, simulated, tmp_path):
    """``--strict``: exit 3 when a flown point misses its scenario's requirements (file still written), else 0."""
    import shutil

    _, _, path = built
    p = tmp_path / "s.h5"
    shutil.copy(path, p)
    res = runner.invoke(app, ["simulate", str(p), "--scenario", "pull", "--strict", "-q"])
    assert res.exit_code == 0, res.output  # no requirements: nothing to miss
    # without --strict a miss is reported, not an error (the fixture's run exited 0)
    with h5py.File(simulated[0]) as f:
        assert len(f["simulation/roll/failures"]) > 0
    res = runner.invoke(app, ["simulate", str(p), "--scenario", "roll", "--strict", "-q"])
    assert res.exit_code == 3 and "strict:" in res.output
    with h5py.File(p) as f:
        assert {"roll", "pull"} <= set(f["simulation"])

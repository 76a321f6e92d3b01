"""The JSBSim import against JSBSim 1.3.3 itself (the oracle of tests/jsbsim_oracle.py).

Tolerances:
* Accelerations, forces and moments at 200 random airborne states per aircraft: relative 1e-6
  of each vector's magnitude (plus 1e-6 of a floor: g for translational, 1 rad/s^2 for angular
  accelerations, the aircraft weight for forces and weight x span for moments, so that vectors
  near zero are not judged by their rounding). Observed errors are about 1e-8: the oracle's
  altitude is resolved to 4e-5 ft on its 1e12 ft planet and its gravity differs from the model's
  constant g0 by 1e-8.
* Trims: JSBSim's ``do_trim`` stops at residual accelerations of about 1e-3 ft/s^2; at its trim
  point the model's accelerations must be below JSBSim's own trim tolerance, and the model's exact
  trim (same trim definition: beta = 0, bank free) must differ from JSBSim's by no more than the
  first-order effect of JSBSim's residual, ``|J^-1 r_J|``, with a factor 2 and a small floor.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

pytest.importorskip("jsbsim")

from jsbsim_oracle import Oracle

from schedgen.models.jsbsim.model import G0, build_with_diagnostics

N_STATES = 200

# sample boxes inside the data range of each aircraft (speeds ft/s, altitude ft)
BOXES = {
    "c172x": {"vt": (90.0, 230.0), "alpha": (-0.08, 0.26), "beta": (-0.3, 0.3), "h": (500.0, 12000.0), "throttle": (0.35, 1.0), "rate": 0.4},
    "f16": {"vt": (300.0, 1200.0), "alpha": (-0.15, 0.7), "beta": (-0.45, 0.45), "h": (1000.0, 40000.0), "throttle": (0.0, 2.0), "rate": 0.6},
}


@pytest.fixture(scope="module", params=["c172x", "f16"])
def setup(request, tmp_path_factory):
    name = request.param
    model, diag, mass = build_with_diagnostics(name)
    oracle = Oracle(name, tmp_path_factory.mktemp(name), dict(model.parameters))
    return name, model, diag, mass, oracle


def _random_state(rng: np.random.Generator, box: dict, nx: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros(nx)
    x[0] = rng.uniform(*box["vt"])
    x[1] = rng.uniform(*box["alpha"])
    x[2] = rng.uniform(*box["beta"])
    x[3] = rng.uniform(-1.0, 1.0)
    x[4] = rng.uniform(-0.6, 0.6)
    x[5] = rng.uniform(-math.pi, math.pi)
    x[6:9] = rng.uniform(-box["rate"], box["rate"], 3)
    x[11] = rng.uniform(*box["h"])
    u = np.array([rng.uniform(*box["throttle"]), rng.uniform(-25, 25), rng.uniform(-20, 20), rng.uniform(-20, 20)])
    return x, u


def _close(ours: np.ndarray, theirs: np.ndarray, floor: float) -> float:
    """Error relative to the vector magnitude (with a floor)."""
    return float(np.linalg.norm(ours - theirs) / (np.linalg.norm(theirs) + floor))


def _compare(name, model, diag, mass, oracle, box, n_states, seed):
    """Compare at ``n_states`` random states; returns the worst relative errors and the redraws."""
    rng = np.random.default_rng(seed)
    worst: dict[str, float] = {}
    skipped = 0
    n = 0
    span = 30.0  # ft, the order of the wingspans (only scales the floor)
    while n < n_states:
        x, u = _random_state(rng, box, model.nx)
        j = oracle.evaluate(x, u)
        bad, settled = False, True
        for k, state in enumerate(model.states[12:], start=12):
            # engine states from JSBSim's steady state; the model's engine runs (rpm above 0.8
            # idle) and JSBSim's steady state must have settled (its time-marching GetSteadyState
            # can end in a limit cycle at a table kink)
            prop = re.search(r"\((propulsion/engine(\[\d+\])?)/", model.long_name(state)).group(1)
            if state.startswith("rpm"):
                x[k] = j["get"](f"{prop}/propeller-rpm")
                p_req = j["get"](f"{prop}/propeller-power-ftlbps")
                unsettled = abs(j["get"](f"{prop}/power-hp") * 550.0 - p_req) > 1e-6 * max(1.0, p_req)
                bad = bad or x[k] < model.validity[state][0]
                settled = settled and not unsettled
            else:
                x[k] = j["get"](f"{prop}/blade-angle")
        if bad:
            skipped += 1
            assert skipped < n_states // 4 + 5, "too many samples where JSBSim's engine is not running"
            continue
        np.testing.assert_allclose(j["state"], x[[0, 1, 2, 3, 4, 6, 7, 8, 11]], rtol=1e-12, atol=1e-4)
        d = [np.asarray(v).ravel() for v in diag(x, u, j["adot"], j["bdot"], j["clsq"])]
        w = mass.weight
        checks = {
            "uvw_dot": (d[0], j["uvw_dot"], 1e-6 * G0),
            "pqr_dot": (d[1], j["pqr_dot"], 1e-6),
            "f_aero": (d[2], j["f_aero"], 1e-3 * w),
            "m_aero": (d[3], j["m_aero"], 1e-3 * w * span),
            "f_prop": (d[4], j["f_prop"], 1e-3 * w),
            "m_prop": (d[5], j["m_prop"], 1e-3 * w * span),
        }
        for key, (ours, theirs, floor) in checks.items():
            err = _close(ours, theirs, floor)
            worst[key] = max(worst.get(key, 0.0), err)
            assert err < 1e-6, f"{name} {key}: ours {ours} JSBSim {theirs} (relative {err:.2e}) at x={x.tolist()} u={u.tolist()}"
        for k in range(12, model.nx):
            # JSBSim's propellers (and unsaturated governors) are in equilibrium here: so are the
            # model's (a governor at its blade-angle limit is outside the model's validity range)
            lo, hi = model.validity[model.states[k]]
            if not settled or model.states[k].startswith("prop_pitch") and not lo + 1e-9 < x[k] < hi - 1e-9:
                continue
            assert abs(d[6][k]) < 1e-3, f"{model.states[k]} rate {d[6][k]} at JSBSim's steady state"
        n += 1
    return worst, skipped


def test_accelerations_forces_and_moments_match_jsbsim(setup):
    name, model, diag, mass, oracle = setup
    worst, skipped = _compare(name, model, diag, mass, oracle, BOXES[name], N_STATES, 1953)
    print(f"\n{name}: worst relative errors over {N_STATES} states: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()) + f"; {skipped} redrawn")


JET = {"vt": (350.0, 800.0), "alpha": (-0.05, 0.2), "beta": (-0.15, 0.15), "h": (2000.0, 30000.0), "throttle": (0.2, 1.0), "rate": 0.2}
PROP = {"vt": (100.0, 220.0), "alpha": (-0.05, 0.2), "beta": (-0.15, 0.15), "h": (500.0, 9000.0), "throttle": (0.4, 1.0), "rate": 0.2}


T38_SCALES = {"fcs/elevator-pos-norm/per-deg": 1 / 20, "fcs/left-aileron-pos-norm/per-deg": 1 / 20,
              "fcs/right-aileron-pos-norm/per-deg": 1 / 20, "fcs/rudder-pos-norm/per-deg": 1 / 30}  # fmt: skip


@pytest.mark.filterwarnings("ignore::schedgen.models.jsbsim.model.EnginePowerWarning")  # the B17's, see test_jsbsim_b17
@pytest.mark.parametrize(
    "name",
    # airliners with 2 and 4 turbines (thrust reversers, inactive water injection), automatic
    # afterburner (F4N), twin jets, a turboprop-less trainer, a c172 with P-factor and
    # induced-velocity aerodynamics (c172p), a constant-speed propeller (c182) and a
    # four-engine bomber with governed propellers (B17); aero/cl-squared drag of a lift with an
    # alpha-rate term (J3Cub, f22: the rates' equations are non-linear and solved by Newton);
    # normalized surface positions given a scale (T38); a twin with governed propellers (c310) at
    # half governor advance: at advance 1 JSBSim 1.3.3's propulsion/set-running leaves its engines
    # stopped (the pa28's too, with its own FCS), so the oracle would have no running engine
    ["737", "B747", "F4N", "f15", "fokker100", "A4", "t6texan2", "c172p", "c182", "B17", "J3Cub", "f22", "T38", "c310"],
)
def test_other_aircraft_match_jsbsim(name, tmp_path):
    params = T38_SCALES if name == "T38" else {"fcs/advance-cmd-norm": 0.5, "fcs/advance-cmd-norm[1]": 0.5} if name == "c310" else {}
    model, diag, mass = build_with_diagnostics(name, **params)
    oracle = Oracle(name, tmp_path, dict(model.parameters))
    _compare(name, model, diag, mass, oracle, PROP if model.nx > 12 else JET, 25, 11)


def test_mass_properties_match_jsbsim(setup):
    name, model, _diag, mass, oracle = setup
    x, u = _random_state(np.random.default_rng(2), BOXES[name], model.nx)
    if model.nx > 12:
        x[12] = 2000.0
    j = oracle.evaluate(x, u)
    cg, inertia = oracle.mass()
    assert mass.weight == pytest.approx(j["weight"], rel=1e-12)
    np.testing.assert_allclose(mass.cg, cg, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(mass.inertia, inertia, rtol=1e-12, atol=1e-8)


def test_implicit_alpha_and_beta_rates_are_the_fixed_point(setup):
    """The model's alpha_dot and beta_dot are the exact solution of the aero's dependence on them:
    feeding them back into the explicit-rate equations reproduces them (a theorem of the solve)."""
    name, model, diag, _mass, _oracle = setup
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, u = _random_state(rng, BOXES[name], model.nx)
        if model.nx > 12:
            x[12] = 2300.0
        xdot = model.evaluate(x, u)
        cl2 = float(diag(x, u, xdot[1], xdot[2], 0.0)[8])  # the lift does not use cl-squared
        again = np.asarray(diag(x, u, xdot[1], xdot[2], cl2)[6]).ravel()
        np.testing.assert_allclose(again, xdot, rtol=1e-10, atol=1e-12)


def _jsbsim_style_residual(model):
    """Trim residual with JSBSim's full-trim definition: beta = 0, bank angle free, level flight;
    unknowns (alpha, phi, throttle, elevator, aileron, rudder[, rpm])."""
    nz = 6 + (model.nx - 12)
    z = ca.SX.sym("z", nz)
    c = ca.SX.sym("c", 2)  # h, vt
    alpha, phi = z[0], z[1]
    a_, b_ = ca.cos(alpha), ca.cos(phi) * ca.sin(alpha)
    theta = ca.atan2(b_, a_)  # gamma = 0 with beta = 0
    x = ca.vertcat(c[1], alpha, 0, phi, theta, 0, 0, 0, 0, 0, 0, c[0], *[z[6 + k] for k in range(model.nx - 12)])
    u = z[2:6]
    xdot = model.dynamics(x, u)
    idx = [0, 1, 2, 6, 7, 8] + list(range(12, model.nx))
    r = ca.vertcat(*[xdot[i] for i in idx])
    return ca.Function("r", [z, c], [r, ca.jacobian(r, z)])


TRIM_POINTS = {
    "c172x": [(h, v) for h in (1500.0, 5000.0, 8500.0) for v in (120.0, 160.0, 195.0)] + [(3000.0, 140.0)],
    "f16": [(h, v) for h in (5000.0, 20000.0, 35000.0) for v in (550.0, 750.0, 950.0)] + [(10000.0, 450.0)],
}


def test_trims_agree_with_jsbsim_do_trim(setup):
    name, model, _diag, _mass, oracle = setup
    fn = _jsbsim_style_residual(model)
    rows = []
    for h, v in TRIM_POINTS[name]:
        t = oracle.trim(h, v)
        assert t is not None, f"JSBSim's do_trim failed at {h} ft, {v} ft/s"
        zj = np.array([t["alpha"], t["phi"], t["throttle"], t["elevator"], t["aileron"], t["rudder"]] + ([t["rpm"]] if model.nx > 12 else []))
        c = np.array([h, v])
        r, J = (np.asarray(a) for a in fn(zj, c))
        r = r.ravel()
        # the model's accelerations at JSBSim's trim are within JSBSim's own trim tolerance
        assert np.abs(r[:3]).max() < 5e-3 and np.abs(r[3:6]).max() < 1e-4, f"residual {r} at JSBSim's trim ({h}, {v})"
        predicted = np.abs(np.linalg.solve(J, r))
        z = zj.copy()
        for _ in range(30):
            rr, JJ = (np.asarray(a) for a in fn(z, c))
            if np.abs(rr).max() < 1e-10:
                break
            z = z - np.linalg.solve(JJ, rr.ravel())
        assert np.abs(np.asarray(fn(z, c)[0])).max() < 1e-8
        diff = np.abs(z - zj)
        bound = 2.0 * predicted + 1e-9 * (1 + np.abs(zj))
        assert np.all(diff <= bound), f"{name} ({h}, {v}): ours {z} JSBSim {zj}, |diff| {diff} > {bound}"
        rows.append((h, v, diff[0], diff[2], diff[3]))
        if name == "f16":
            # a symmetric aircraft: schedgen's own trim (wings level, beta free) is the same point
            from schedgen.config import Condition, TrimOptions
            from schedgen.envelope.trim import trim_grid

            res = trim_grid(model, np.array([h]), np.array([v]), Condition(0.0, 0.0, 0.0), TrimOptions())
            assert res.feasible[0] and res.residual[0] < 1e-8
            ours = np.array([res.x[0, 1], res.x[0, 3], *res.u[0]])
            assert np.all(np.abs(ours - z) <= 1e-7 * (1 + np.abs(z))), f"schedgen trim {ours} vs {z}"
    print(f"\n{name}: max |d alpha| {max(r[2] for r in rows):.1e} rad, |d throttle| {max(r[3] for r in rows):.1e}, |d elevator| {max(r[4] for r in rows):.1e} deg over {len(rows)} trims")


def test_schedgen_trim_matches_model_trim_conditions(setup):
    """schedgen's own trim (wings level, beta free) converges to 1e-8 at JSBSim-trimmable points."""
    from schedgen.config import Condition, TrimOptions
    from schedgen.envelope.trim import trim_grid

    name, model, *_ = setup
    hs = np.array(sorted({h for h, _ in TRIM_POINTS[name]}))
    vs = np.array(sorted({v for _, v in TRIM_POINTS[name]}))[:3]
    res = trim_grid(model, hs, vs, Condition(0.0, 0.0, 0.0), TrimOptions())
    assert res.feasible.all(), res.reason
    assert np.nanmax(res.residual) < 1e-8


def test_rotating_earth_difference_is_quantified(tmp_path):
    """JSBSim's default planet (WGS84, J2 gravity, rotating) differs from the model's flat Earth by
    Coriolis (2 Omega V ~ 0.03 ft/s^2 at 200 ft/s), centripetal (<= 0.11 ft/s^2) and gravity
    (<= 0.09 ft/s^2 at the equator) terms: below 0.25 ft/s^2 in the body accelerations."""
    model, diag, _mass = build_with_diagnostics("c172x")
    earth = Oracle("c172x", tmp_path, dict(model.parameters), earth=True)
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(20):
        x, u = _random_state(rng, BOXES["c172x"], model.nx)
        j = earth.evaluate(x, u)
        x[12] = j["rpm"]
        d = np.asarray(diag(x, u, j["adot"], j["bdot"], j["clsq"])[0]).ravel()
        worst = max(worst, float(np.abs(d - j["uvw_dot"]).max()))
    assert 1e-4 < worst < 0.25
    print(f"\nflat vs WGS84 rotating Earth: largest body-acceleration difference {worst:.3f} ft/s^2")


def test_paths_and_names(tmp_path):
    from schedgen import models

    m = models.load("jsbsim:f16")
    assert m.name == "jsbsim:f16" and m.states[:3] == ["vt", "alpha", "beta"]
    src = Path(__import__("jsbsim").get_default_root_dir()) / "aircraft" / "f16" / "f16.xml"
    m2 = models.load(f"jsbsim:{src}")
    x = np.zeros(m.nx)
    x[0], x[1], x[11] = 600.0, 0.05, 10000.0
    u = np.array([0.6, -1.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.evaluate(x, u), m2.evaluate(x, u))


def test_governed_propeller_trims_on_and_off_its_stops():
    """A constant-speed propeller (c182) trims with the governor in control (blade between its
    stops, speed at the governed 2400 rpm) and saturated on its fine stop at low speed (blade at
    minpitch, speed below the governed one); at every trim the whole state derivative vanishes,
    the blade-angle rate included (zero by the trim's construction, checked on the dynamics)."""
    from schedgen.config import Condition, TrimOptions
    from schedgen.envelope.trim import trim_grid

    model = build_with_diagnostics("c182")[0]
    res = trim_grid(model, np.array([2000.0]), np.array([120.0, 200.0]), Condition(0.0, 0.0, 0.0), TrimOptions())
    assert res.feasible.all(), res.reason
    lo, hi = model.validity["prop_pitch"]
    slow, fast = res.x
    assert slow[13] == pytest.approx(lo) and slow[12] < 2400.0 - 1.0
    assert lo < fast[13] < hi and fast[12] == pytest.approx(2400.0)
    for x, u in zip(res.x, res.u, strict=True):
        xdot = model.evaluate(x, u)
        np.testing.assert_allclose(xdot[[0, 1, 2, 6, 7, 8, 12, 13]], 0.0, atol=1e-8)


@pytest.mark.parametrize("name", ["J3Cub", "f22"])
def test_nonlinear_rate_equations_are_solved_to_rounding(name):
    """Where a cl-squared drag makes the alpha- and beta-rate equations non-linear, the unrolled
    Newton solve still returns their fixed point (residual at rounding level)."""
    model, diag, _ = build_with_diagnostics(name)
    rng = np.random.default_rng(8)
    for _ in range(30):
        x, u = _random_state(rng, PROP if model.nx > 12 else JET, model.nx)
        if model.nx > 12:
            x[12] = 2000.0
        xdot = model.evaluate(x, u)
        cl2 = float(diag(x, u, xdot[1], xdot[2], 0.0)[8])
        again = np.asarray(diag(x, u, xdot[1], xdot[2], cl2)[6]).ravel()
        np.testing.assert_allclose(again, xdot, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    ("name", "aileron"),
    # range x gain of aerosurface_scales (737: +-0.3 rad elevator; c310: -14..4 deg), actuator
    # clipto (c172x elevator +-0.34 rad) and the c172x's effective aileron 0.5 (left - right) of
    # two clipped actuators (-0.35..0.26 rad each: +-0.305 rad)
    [("737", "fcs/left-aileron-pos-rad"), ("c172x", "fcs/effective-aileron-pos"), ("c310", "fcs/left-aileron-pos-rad")],
)
def test_surface_limits_are_the_travel_of_the_aircrafts_own_fcs(name, aileron):
    """Oracle: JSBSim with the aircraft's own FCS, stick and trim held at both stops until the
    surfaces stop moving; the positions its aerodynamics reads are the model's input limits."""
    import jsbsim

    model = build_with_diagnostics(name)[0]
    reached: dict[str, list[float]] = {"elevator": [], "aileron": [], "rudder": []}
    for stop in (-1.0, 1.0):
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        assert fdm.load_model(name)
        fdm["ic/h-sl-ft"], fdm["ic/vt-fps"] = 5000.0, 200.0
        fdm.run_ic()
        for axis in ("elevator", "aileron", "rudder"):
            fdm[f"fcs/{axis}-cmd-norm"] = stop
        for trim in ("pitch", "roll", "yaw"):
            fdm[f"fcs/{trim}-trim-cmd-norm"] = stop
        fdm.suspend_integration()  # the aircraft held: only the FCS runs
        for _ in range(600):  # 5 s at 120 Hz: every rate-limited actuator reaches its stop
            fdm.run()
        for axis, prop in (("elevator", "fcs/elevator-pos-rad"), ("aileron", aileron), ("rudder", "fcs/rudder-pos-rad")):
            reached[axis].append(math.degrees(fdm[prop]))
    for axis, values in reached.items():
        assert model.input_limits[axis] == pytest.approx((min(values), max(values)), abs=1e-9), axis


def test_surface_limits_through_the_tied_deg_and_rad_positions(tmp_path):
    """JSBSim ties ``fcs/elevator-pos-deg`` to the ``-rad`` position the 737's FCS writes: an
    aerodynamics reading the deg form gets the same travel (checked against JSBSim above)."""
    import shutil

    import jsbsim

    src = Path(jsbsim.get_default_root_dir()) / "aircraft" / "737"
    shutil.copytree(src, tmp_path / "737")
    xml = tmp_path / "737" / "737.xml"
    text = xml.read_text()
    assert "<property>fcs/elevator-pos-rad</property>" in text and "<property>fcs/mag-elevator-pos-rad</property>" in text
    d2r = f"<value>{math.pi / 180.0!r}</value>"  # inside <product>s: the same physics
    text = text.replace("<property>fcs/elevator-pos-rad</property>", f"<property>fcs/elevator-pos-deg</property>{d2r}")
    text = text.replace("<property>fcs/mag-elevator-pos-rad</property>", f"<abs><property>fcs/elevator-pos-deg</property></abs>{d2r}")
    assert "elevator-pos-rad</property>" not in text.split("<aerodynamics>")[1]
    xml.write_text(text)
    ours = build_with_diagnostics(str(xml))[0]
    assert ours.input_limits["elevator"] == pytest.approx(build_with_diagnostics("737")[0].input_limits["elevator"], abs=1e-9)

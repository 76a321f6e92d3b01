"""The adaptive design data as stored in /design/<loop>/adaptive of the bundled F-16 schedule.

Oracles: the chapter's equations evaluated with numpy on the *stored* matrices (30.63, 30.96-30.98,
30.81), scipy's RegularGridInterpolator for the lookup between nodes, and the CF conventions of the
file contract (units or element_units, long_name, dimension scales, flag_values, xarray opens it).
"""

import re

import h5py
import numpy as np
import pytest
from conftest import ROOT, build_schedule
from scipy.interpolate import RegularGridInterpolator

from schedgen.analysis.adaptive_check import check_adaptive
from schedgen.schedule.lookup import open_schedule


@pytest.fixture(scope="module")
def f16(tmp_path_factory):
    """configs/f16.toml's envelope and loops with their adaptive tables, trimmed and designed, with the
    shipped *untuned* weights (the [design.tune] tables dropped) and mode mrac: the weights and law the
    phase-1 independent computation of the midpoint below used."""
    lines, skip = [], False
    for line in (ROOT / "configs" / "f16.toml").read_text().splitlines():
        if line.strip() == "[[simulate]]":
            break  # trim and design only
        skip = skip or line.strip() == "[design.tune]"
        if skip and (not line.strip() or line.startswith("#")):
            skip = False
        if not skip:
            lines.append(line)
    text = "\n".join(lines) + "\n"
    assert "[design.tune]" not in text and 'mode = "observer"' in text
    text = text.replace('mode = "observer"', 'mode = "mrac"')  # the law whose Lyapunov midpoint the check must report
    return build_schedule(tmp_path_factory.mktemp("adaptive"), text, "f16.h5")


def test_stored_equations_hold_at_every_node(f16):
    with h5py.File(f16) as f:
        a = f["design/lateral/adaptive"]
        ok = a["designed"][()].astype(bool)
        assert ok.sum() >= 100  # the bundled envelope: every baseline-designed lateral node
        assert (ok == f["design/lateral/designed"][()].astype(bool)).all()
        nu = float(a.attrs["nu"])
        Q, Q0 = a.attrs["lyapunov_q"], a.attrs["q0"]
        P, Pn, Ln, Acl = (a[k][()][ok] for k in ("P", "P_nu", "L_nu", "A_cl"))
        A, B, K = a["A"][()][ok], a["B"][()][ok], a["K_servo"][()][ok]
        g = f["design/lateral"]
        Ap, Bp, Cp, Dp = (g[k][()][ok] for k in ("A_p", "B_p", "C_p", "D_p"))
    n = P.shape[-1]
    # servo system (30.81) from the stored design plant, and A_cl = A - B K_servo (30.84-30.86)
    assert np.array_equal(A[:, 2:, 2:], Ap) and np.array_equal(A[:, :2, 2:], Cp) and (A[:, :, :2] == 0).all()
    assert np.array_equal(B[:, 2:], Bp) and np.array_equal(B[:, :2], Dp)
    assert np.allclose(Acl, A - B @ K, rtol=0, atol=1e-12 * np.abs(A).max())
    T = lambda M: np.swapaxes(M, -1, -2)  # noqa: E731
    nrm = lambda M: np.linalg.norm(M, axis=(-2, -1))  # noqa: E731
    # (30.63): residual relative to the size of its terms, <= 1e-10 at every node
    lyap = nrm(T(Acl) @ P + P @ Acl + Q) / (nrm(T(Acl) @ P) + nrm(P @ Acl) + nrm(Q))
    assert lyap.max() <= 1e-10, lyap.max()
    # (30.97) with (30.98)
    r = nu / (nu + 1.0)
    Qn = Q0 + (nu + 1.0) / nu * np.eye(n)
    lin = Pn @ T(Acl) + Acl @ Pn
    ric = nrm(lin - Pn @ Pn / r + Qn) / (nrm(lin) + nrm(Pn @ Pn / r) + nrm(Qn))
    assert ric.max() <= 1e-10, ric.max()
    assert np.array_equal(Ln, (1.0 + 1.0 / nu) * Pn)  # (30.96): exactly
    assert (np.linalg.eigvalsh(P)[:, 0] > 0).all() and (np.linalg.eigvalsh(Pn)[:, 0] > 0).all()
    assert (np.linalg.eigvals(Acl - Ln).real.max(axis=1) < 0).all()  # (30.100)-(30.102)


def test_cf_conventions_of_the_adaptive_group(f16):
    xr = pytest.importorskip("xarray")
    with h5py.File(f16) as f:
        a = f["design/lateral/adaptive"]
        for name, ds in a.items():
            assert "long_name" in ds.attrs, name
            assert ("units" in ds.attrs) != ("element_units" in ds.attrs), name
            if ds.ndim and not ds.is_scale:
                assert all(len(d) for d in ds.dims), name  # every dimension has its scale
        assert list(a["designed"].attrs["flag_values"]) == [0, 1]
        assert str(a["gamma"].attrs["element_units"]).startswith("(loop_input unit")
        assert a.attrs["mode"] == "mrac" and a.attrs["regressor"] == "state,bias,abs(beta)*p,feedforward"
    ds = xr.open_dataset(f16, engine="h5netcdf", group="design/lateral/adaptive")
    assert ds["P"].dims == ("altitude", "airspeed", "servo_state", "servo_state_wrt")
    assert list(ds["regressor"].values)[-2:] == ["u_ff_aileron", "u_ff_rudder"]


def test_lookup_adaptive_nodes_exact_and_multilinear_between(f16):
    sched = open_schedule(f16)
    with h5py.File(f16) as f:
        a = f["design/lateral/adaptive"]
        alt, spd = a["altitude"][()], a["airspeed"][()]
        P, tmax = a["P"][()], a["theta_max"][()]
    g = sched.lookup_adaptive("lateral", altitude=np.array([10000.0]), airspeed=np.array([500.0]))
    i, j = int(np.flatnonzero(alt == 10000.0)[0]), int(np.flatnonzero(spd == 500.0)[0])
    assert np.array_equal(g.P[0], P[i, j]) and np.array_equal(g.theta_max[0], tmax[i, j])
    # inside a fully designed block: scipy's multilinear interpolation of the stored nodes
    q = np.array([[12345.0, 555.0], [7500.0, 612.5], [10000.0, 820.0]])
    g = sched.lookup_adaptive("lateral", altitude=q[:, 0], airspeed=q[:, 1])
    ref = RegularGridInterpolator((alt, spd), P)(q)
    assert np.allclose(g.P, ref, rtol=1e-13, atol=1e-13 * np.abs(P[np.isfinite(P)]).max())
    assert g.WB.shape == (3, 5, 2) and g.mode == "mrac" and np.array_equal(g.L, np.zeros((3, 5, 5)))


def test_check_reports_the_lyapunov_midpoint(f16):
    # phase-1 finding, independent computation: the interpolated P and A_cl halfway between
    # (5000 ft, 150 ft/s) and (5000 ft, 200 ft/s) violate A_cl^T P + P A_cl < 0
    sched = open_schedule(f16)
    (lc,) = check_adaptive(sched, ["lateral"])
    bad = [(c.lower, c.upper) for c in lc.failing]
    assert ({"altitude": 5000.0, "airspeed": 150.0}, {"altitude": 5000.0, "airspeed": 200.0}) in bad
    c = next(c for c in lc.failing if c.lower == {"altitude": 5000.0, "airspeed": 150.0})
    # the oracle: the same inequality with numpy on the mean of the two stored nodes
    with h5py.File(f16) as f:
        a = f["design/lateral/adaptive"]
        i = int(np.flatnonzero(a["altitude"][()] == 5000.0)[0])
        P = 0.5 * (a["P"][i, 0] + a["P"][i, 1])
        Acl = 0.5 * (a["A_cl"][i, 0] + a["A_cl"][i, 1])
    lhs = np.linalg.eigvalsh(0.5 * (Acl.T @ P + P @ Acl + (Acl.T @ P + P @ Acl).T))[-1] / np.linalg.eigvalsh(P)[-1]
    assert lhs > 0 and abs(c.mrac_margin - lhs) <= 1e-9 * abs(lhs)
    assert len(lc.cells) > 300 and all(re.match(r"^[A-Za-z_]", k) for k in c.centre)
    assert all(x.observer_margin < 0 for x in lc.cells)  # the observer's inequality holds at every midpoint

"""Gain lookup: node exactness, agreement with scipy, the cubic scheme, holes, extrapolation, bad files.

Oracles: the stored node values themselves (bit-exact at nodes), scipy's RegularGridInterpolator
(linear and nearest; tolerance 1e-12 relative to the data's magnitude: both compute the same
convex combination, only the rounding order differs), and analytic functions written into
synthetic schedules (the cubic scheme is exact for quadratics in each axis, to 1e-10 relative).
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from schedgen.errors import LookupError_, ScheduleFileError
from schedgen.schedule import FIELDS, GAIN_FIELDS, HoleFilledWarning, open_schedule
from schedgen.schedule.file import FORMAT, ensure_scale, write_variable


@pytest.fixture(scope="module")
def small(small_schedule) -> Path:
    return small_schedule  # read only here (copied where changed)


@pytest.fixture(scope="module")
def small3d(small_3d_schedule) -> Path:
    return small_3d_schedule


def synthetic(path: Path, axes: dict[str, np.ndarray], fn, designed: np.ndarray | None = None) -> Path:
    """A minimal schedule (root metadata, axis scales, one loop 'syn') whose every table entry
    ``e`` is ``(e + 1) * fn(*grid)``; written with schedule.py's own helpers."""
    grid = np.meshgrid(*axes.values(), indexing="ij")
    base = fn(*grid)
    shape = base.shape
    designed = np.ones(shape, bool) if designed is None else designed
    sizes = {"K_I": (2, 2), "K_Px": (2, 3), "K_Pxref": (2, 2), "A_ref": (2, 2), "B_ref": (2, 2), "C_ref": (2, 2),
             "D_ref": (2, 2), "x_trim": (3,), "u_trim": (2,), "y_trim": (2,)}
    dims = {"K_I": ["loop_input", "loop_output"], "K_Px": ["loop_input", "loop_state"], "K_Pxref": ["loop_input", "ref_state"],
            "A_ref": ["ref_state", "ref_state_wrt"], "B_ref": ["ref_state", "command"], "C_ref": ["loop_output", "ref_state"],
            "D_ref": ["loop_output", "command"], "x_trim": ["loop_state"], "u_trim": ["loop_input"], "y_trim": ["loop_output"]}
    with h5py.File(path, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["axes"] = ",".join(axes)
        f.attrs["config"] = ""
        for name, v in axes.items():
            ensure_scale(f, name, v, "u", name)
        t = f.create_group("trim")
        write_variable(t, "reason", np.where(designed, "", "synthetic hole").astype(object), list(axes), "1", "r")
        g = f.create_group("design").create_group("syn")
        for dim, names in (("loop_state", ["a", "b", "c"]), ("loop_state_wrt", ["a", "b", "c"]), ("loop_input", ["u1", "u2"]),
                           ("loop_output", ["y1", "y2"]), ("ref_state", ["y1_ref", "y2_ref"]),
                           ("ref_state_wrt", ["y1_ref", "y2_ref"]), ("command", ["y1_cmd", "y2_cmd"])):
            ensure_scale(g, dim, names, "1", dim)
        for name, v in axes.items():
            ensure_scale(g, name, v, "u", name)
        for k, s in sizes.items():
            e = np.arange(1, int(np.prod(s)) + 1, dtype=float).reshape(s)
            data = base.reshape(*shape, *(1,) * len(s)) * e
            data = np.where(designed.reshape(*shape, *(1,) * len(s)), data, np.nan)
            write_variable(g, k, data, [*axes, *dims[k]], "1", k)
        write_variable(g, "designed", designed.astype(np.int8), list(axes), "1", "d")
        write_variable(g, "reason", np.where(designed, "", "trim infeasible").astype(object), list(axes), "1", "r")
    return path


# ------------------------------------------------------------------------------------------ nodes


@pytest.mark.parametrize("method", ["linear", "nearest", "cubic"])
def test_nodes_exact(small, method):
    sched = open_schedule(small)
    for loop in sched.loops:
        L = sched.loop(loop)
        alt, spd = sched.breakpoints["altitude"], sched.breakpoints["airspeed"]
        ii, jj = np.nonzero(L.designed)
        vec = sched.lookup(loop, altitude=alt[ii], airspeed=spd[jj], method=method)
        for n, (i, j) in enumerate(zip(ii, jj)):
            g = sched.lookup(loop, altitude=float(alt[i]), airspeed=float(spd[j]), method=method)
            for k in FIELDS:
                stored = L.nodes(k)[i, j]
                assert np.array_equal(g.get(k), stored), (loop, k, i, j)  # bit-exact, scalar path
                assert np.array_equal(vec.get(k)[n], stored), (loop, k, i, j)  # and vectorized
            assert not g.filled and not g.outside


def test_nodes_exact_3d(small3d):
    sched = open_schedule(small3d)
    assert sched.axes == ("altitude", "airspeed", "xcg")
    L = sched.loop("lateral")
    idx = np.argwhere(L.designed)
    pts = {a: sched.breakpoints[a][idx[:, d]] for d, a in enumerate(sched.axes)}
    g = sched.lookup("lateral", **pts)
    assert np.array_equal(g.K_Px, L.nodes("K_Px")[tuple(idx.T)])


# ------------------------------------------------------------------------------------------ scipy


def _designed_box(L, sched):
    """Query points uniformly inside the fully designed box altitude [0, 20000] x airspeed [350, 750]."""
    assert L.designed[:2, 1:].all()
    rng = np.random.default_rng(1)
    return rng.uniform(0.0, 20000.0, 300), rng.uniform(350.0, 750.0, 300)


@pytest.mark.parametrize("method", ["linear", "nearest"])
def test_agrees_with_regular_grid_interpolator(small, method):
    sched = open_schedule(small)
    for loop in sched.loops:
        L = sched.loop(loop)
        alt, spd = _designed_box(L, sched)
        g = sched.lookup(loop, altitude=alt, airspeed=spd, method=method)
        assert not g.filled.any()
        pts = np.column_stack([alt, spd])
        for k in FIELDS:
            raw = L.nodes(k)  # NaN holes: scipy would propagate them, so a hit would show
            rgi = RegularGridInterpolator((sched.breakpoints["altitude"], sched.breakpoints["airspeed"]), raw, method=method)
            want = rgi(pts)
            scale = max(1.0, np.nanmax(np.abs(raw)))
            np.testing.assert_allclose(g.get(k), want, rtol=0, atol=1e-12 * scale, err_msg=f"{loop}/{k}")


def test_agrees_with_scipy_3d(small3d):
    sched = open_schedule(small3d)
    L = sched.loop("pitch")
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(0, 20000, 200), rng.uniform(350, 750, 200), rng.uniform(0.3, 0.35, 200)])
    assert L.designed[:2, 1:, :].all()
    g = sched.lookup("pitch", altitude=pts[:, 0], airspeed=pts[:, 1], xcg=pts[:, 2])
    rgi = RegularGridInterpolator(tuple(sched.breakpoints.values()), L.nodes("K_Px"))
    np.testing.assert_allclose(g.K_Px, rgi(pts), rtol=0, atol=1e-12 * np.nanmax(np.abs(L.nodes("K_Px"))))


def test_vectorized_broadcast_matches_scalar(small):
    sched = open_schedule(small)
    alt = np.array([[1000.0], [15000.0]])
    spd = np.array([400.0, 600.0, 700.0])
    g = sched.lookup("lateral", altitude=alt, airspeed=spd)
    assert g.K_Px.shape == (2, 3, 2, 3) and g.x_trim.shape == (2, 3, 3) and g.filled.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            s = sched.lookup("lateral", altitude=float(alt[i, 0]), airspeed=float(spd[j]))
            np.testing.assert_allclose(g.K_Px[i, j], s.K_Px, rtol=1e-14)
    part = sched.lookup("lateral", altitude=alt, airspeed=spd, fields=GAIN_FIELDS)
    np.testing.assert_array_equal(part.K_I, g.K_I)
    assert part.A_ref.shape == (2, 3, 0, 0)


# ------------------------------------------------------------------------------------------ cubic


def _quad(x, y, z=None):
    out = (1.0 + 0.3 * x - 0.2 * x * x) * (2.0 - 0.5 * y + 0.7 * y * y)
    return out if z is None else out * (1.0 + z - 0.4 * z * z)


def test_cubic_reproduces_quadratics_nonuniform_3d(tmp_path):
    axes = {"altitude": np.array([0.0, 0.3, 1.1, 1.5, 2.6]), "airspeed": np.array([1.0, 1.4, 2.5, 3.0]),
            "xcg": np.array([0.0, 0.5, 0.7])}
    sched = open_schedule(synthetic(tmp_path / "q.h5", axes, _quad))
    rng = np.random.default_rng(3)
    x, y, z = rng.uniform(0, 2.6, 500), rng.uniform(1.0, 3.0, 500), rng.uniform(0, 0.7, 500)
    g = sched.lookup("syn", altitude=x, airspeed=y, xcg=z, method="cubic")
    np.testing.assert_allclose(g.K_I[:, 0, 0], _quad(x, y, z), rtol=1e-10)
    np.testing.assert_allclose(g.K_Px[:, 1, 2], 6 * _quad(x, y, z), rtol=1e-10)
    s = sched.lookup("syn", altitude=float(x[0]), airspeed=float(y[0]), xcg=float(z[0]), method="cubic")
    np.testing.assert_allclose(s.K_I[0, 0], _quad(x[0], y[0], z[0]), rtol=1e-10)
    # linear is exact only for multilinear data, cubic beyond: check linear is NOT exact here
    lin = sched.lookup("syn", altitude=x, airspeed=y, xcg=z)
    assert np.abs(lin.K_I[:, 0, 0] - _quad(x, y, z)).max() > 1e-3


def test_linear_and_cubic_reproduce_linear_functions(tmp_path):
    axes = {"altitude": np.array([0.0, 1.0, 3.0, 3.5]), "airspeed": np.array([2.0, 5.0, 6.0])}
    f = lambda x, y: 1.0 + 2.0 * x - 3.0 * y + 0.5 * x * y  # noqa: E731  (multilinear)
    sched = open_schedule(synthetic(tmp_path / "l.h5", axes, f))
    rng = np.random.default_rng(4)
    x, y = rng.uniform(0, 3.5, 400), rng.uniform(2, 6, 400)
    for method in ("linear", "cubic"):
        g = sched.lookup("syn", altitude=x, airspeed=y, method=method)
        np.testing.assert_allclose(g.K_I[:, 0, 0], f(x, y), rtol=1e-12, atol=1e-12, err_msg=method)


def test_cubic_converges_third_order(tmp_path):
    f = lambda x, y: np.sin(2.0 * x) * np.cos(y)  # noqa: E731
    xq = np.linspace(0.05, 2.95, 997)
    yq = np.full_like(xq, 0.5)  # on the airspeed node: only the altitude direction interpolates
    errs = {"linear": [], "cubic": []}
    for n in (9, 17, 33, 65):
        axes = {"altitude": np.linspace(0.0, 3.0, n), "airspeed": np.array([0.0, 0.5, 1.0])}
        sched = open_schedule(synthetic(tmp_path / f"c{n}.h5", axes, f))
        for m in errs:
            g = sched.lookup("syn", altitude=xq, airspeed=yq, method=m, fields=["K_I"])
            errs[m].append(np.abs(g.K_I[:, 0, 0] - f(xq, yq)).max())
    lin_rate = np.log2(np.array(errs["linear"][:-1]) / np.array(errs["linear"][1:]))
    cub_rate = np.log2(np.array(errs["cubic"][:-1]) / np.array(errs["cubic"][1:]))
    assert (lin_rate > 1.8).all(), lin_rate
    assert (cub_rate > 2.7).all(), cub_rate  # O(h^3): exact for quadratics, not for cubics
    assert errs["cubic"][-1] < 5e-5 and errs["cubic"][-1] < errs["linear"][-1] / 10


# ------------------------------------------------------------------------------------------ holes


def test_hole_error_names_hole_and_reason(small):
    sched = open_schedule(small)
    with pytest.raises(LookupError_) as exc:
        sched.lookup("lateral", altitude=10000.0, airspeed=200.0)
    msg = str(exc.value)
    assert "altitude=20000, airspeed=150" in msg and "trim infeasible" in msg and "insufficient thrust" in msg
    assert "holes='nearest'" in msg
    with pytest.raises(LookupError_, match="altitude=40000, airspeed=150"):
        sched.lookup("pitch", altitude=np.array([1000.0, 40000.0]), airspeed=np.array([400.0, 150.0]))


def test_hole_at_zero_weight_is_not_used(small):
    sched = open_schedule(small)
    # on the designed node (20000, 350), next to the hole (20000, 150): the stencil used is one node
    g = sched.lookup("lateral", altitude=20000.0, airspeed=350.0)
    assert not g.filled
    # on the designed edge between (0, 150) and (0, 350): no hole used
    sched.lookup("lateral", altitude=0.0, airspeed=200.0)
    # the cubic stencil is wider: (5000, 600) has a clean linear cell but reaches the hole (40000, 350)
    sched.lookup("lateral", altitude=5000.0, airspeed=600.0)
    with pytest.raises(LookupError_, match="altitude=40000, airspeed=350"):
        sched.lookup("lateral", altitude=5000.0, airspeed=600.0, method="cubic")


def test_hole_nearest_fills_and_flags(small):
    sched = open_schedule(small)
    L = sched.loop("lateral")
    with pytest.warns(HoleFilledWarning, match="altitude=20000, airspeed=150"):
        g = sched.lookup("lateral", altitude=20000.0, airspeed=150.0, holes="nearest")
    assert g.filled and len(g.filled_nodes) == 1
    fn = g.filled_nodes[0]
    assert fn.node == {"altitude": 20000.0, "airspeed": 150.0}
    # nearest in grid-index distance: (0,0) and (1,1) are both at distance 1; the lower C-order index wins
    assert fn.source == {"altitude": 0.0, "airspeed": 150.0}
    assert "insufficient thrust" in fn.reason
    assert np.array_equal(g.K_Px, L.nodes("K_Px")[0, 0])
    assert np.isnan(L.nodes("K_Px")[1, 0]).all()  # the stored hole stays NaN
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HoleFilledWarning)
        v = sched.lookup("lateral", altitude=np.array([10000.0, 1000.0]), airspeed=np.array([250.0, 600.0]), holes="nearest")
    assert v.filled.tolist() == [True, False]
    assert np.isfinite(v.K_Px).all()
    # the fill is a plain multilinear interpolation of the filled table
    F = L.filled_nodes("K_Px")
    want = 0.25 * (F[0, 0] + F[0, 1] + F[1, 0] + F[1, 1])
    np.testing.assert_allclose(v.K_Px[0], want, rtol=1e-13)


def test_nothing_designed(tmp_path):
    axes = {"altitude": np.array([0.0, 1.0]), "airspeed": np.array([1.0, 2.0])}
    sched = open_schedule(synthetic(tmp_path / "e.h5", axes, lambda x, y: x + y, designed=np.zeros((2, 2), bool)))
    with pytest.raises(LookupError_, match="no designed node"):
        sched.lookup("syn", altitude=0.5, airspeed=1.5, holes="nearest")


# ------------------------------------------------------------------------------------------ extrapolation


def test_extrapolation_clamp_and_error(small):
    sched = open_schedule(small)
    g = sched.lookup("lateral", altitude=-500.0, airspeed=900.0)
    ref = sched.lookup("lateral", altitude=0.0, airspeed=750.0)
    assert g.outside and not ref.outside
    assert np.array_equal(g.K_Px, ref.K_Px)
    with pytest.raises(LookupError_, match=r"airspeed = 900 is outside the grid range \[150, 750\] ft/s"):
        sched.lookup("lateral", altitude=0.0, airspeed=900.0, extrapolate="error")
    with pytest.raises(LookupError_, match=r"altitude = -500 is outside the grid range \[0, 40000\] ft"):
        sched.lookup("lateral", altitude=np.array([0.0, -500.0]), airspeed=np.array([400.0, 400.0]), extrapolate="error")
    v = sched.lookup("lateral", altitude=np.array([0.0, -500.0]), airspeed=np.array([900.0, 400.0]))
    assert v.outside.tolist() == [True, True]
    with pytest.raises(LookupError_, match="not a finite number"):
        sched.lookup("lateral", altitude=float("nan"), airspeed=400.0)


def test_bad_arguments(small, small3d):
    sched = open_schedule(small)
    with pytest.raises(LookupError_, match=r"no loop 'yaw'.*available loops: \['pitch', 'lateral'\]"):
        sched.lookup("yaw", altitude=0.0, airspeed=400.0)
    with pytest.raises(LookupError_, match="missing"):
        sched.lookup("pitch", altitude=0.0)
    with pytest.raises(LookupError_, match=r"missing \['xcg'\]"):
        open_schedule(small3d).lookup("pitch", altitude=0.0, airspeed=400.0)
    with pytest.raises(LookupError_, match="method 'spline'"):
        sched.lookup("pitch", altitude=0.0, airspeed=400.0, method="spline")
    with pytest.raises(LookupError_, match="holes"):
        sched.lookup("pitch", altitude=0.0, airspeed=400.0, holes="zero")


def test_labels_and_law(small):
    g = open_schedule(small).lookup("lateral", altitude=0.0, airspeed=400.0)
    rows, cols = g.labels("K_Px")
    assert rows == ["aileron [deg]", "rudder [deg]"]
    assert cols == ["beta [rad]", "p [rad/s]", "r [rad/s]"]
    assert g.labels("K_I")[1] == ["p_stab [rad/s]", "beta [rad]"]
    assert g.ref_states == ("p_stab_ref", "beta_ref")
    assert g.control_law.startswith("u = u_trim - K_I e_yI")


# ------------------------------------------------------------------------------------------ bad files


def test_bad_files(small, tmp_path):
    text = tmp_path / "text.h5"
    text.write_text("not an HDF5 file\n")
    with pytest.raises(ScheduleFileError, match="cannot be read"):
        open_schedule(text)
    with pytest.raises(ScheduleFileError, match="does not exist"):
        open_schedule(tmp_path / "missing.h5")
    cut = tmp_path / "cut.h5"
    shutil.copyfile(small, cut)
    with open(cut, "r+b") as fh:
        fh.truncate(cut.stat().st_size // 2)
    with pytest.raises(ScheduleFileError, match="truncated or corrupt"):
        open_schedule(cut)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(ScheduleFileError, match="not a schedgen schedule"):
        open_schedule(other)
    trim_only = tmp_path / "trim_only.h5"
    shutil.copyfile(small, trim_only)
    with h5py.File(trim_only, "r+") as f:
        del f["design"]
    with pytest.raises(ScheduleFileError, match="no /design group"):
        open_schedule(trim_only)


# ------------------------------------------------------------------------------------------ CLI


def test_cli_lookup(small, small3d):
    import json

    from typer.testing import CliRunner

    from schedgen.cli import app

    run = lambda *a: CliRunner().invoke(app, [str(x) for x in a])  # noqa: E731
    r = run("lookup", small, "--loop", "lateral", "--altitude", 10000, "--airspeed", 500)
    assert r.exit_code == 0, r.output
    assert "K_Px  [input unit / state unit]" in r.output and "aileron [deg]" in r.output and "beta [rad]" in r.output
    r = run("lookup", small3d, "--loop", "pitch", "--altitude", 10000, "--airspeed", 500, "--at", "xcg=0.32", "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    g = open_schedule(small3d).lookup("pitch", altitude=10000.0, airspeed=500.0, xcg=0.32)
    got = doc["loops"][0]
    assert got["point"] == {"altitude": 10000.0, "airspeed": 500.0, "xcg": 0.32}
    assert np.array_equal(np.array(got["K_Px"]["values"]), g.K_Px)
    assert got["K_Px"]["columns"] == ["alpha [rad]", "q [rad/s]"]
    for args, msg, code in [
        (("--altitude", 1, "--airspeed", 400), "missing ['xcg']", 1),
        (("--altitude", 1, "--airspeed", 400, "--at", "xcg"), "expected NAME=VALUE", 2),  # malformed: a usage error
        (("--altitude", 1, "--airspeed", 400, "--at", "xcg=0.3", "--loop", "yaw"), "available loops", 1),
        (("--altitude", 1, "--airspeed", 9000, "--at", "xcg=0.3", "--extrapolate", "error"), "outside the grid range", 1),
        (("--altitude", 30000, "--airspeed", 200, "--at", "xcg=0.3"), "which has no design", 1),
    ]:
        r = run("lookup", small3d, *args)
        assert r.exit_code == code, (args, r.output)
        assert r.output.startswith("error: ") and msg in r.output and r.output.count("\n") == 1, r.output

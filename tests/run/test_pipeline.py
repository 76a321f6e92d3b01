"""The staged pipeline and `schedgen run`: file contents, equivalence of the two routes, and the
design stage on linear models brought from elsewhere."""

import h5py
import numpy as np
import pytest
import scipy.linalg
import xarray as xr
from conftest import DESIGN_SECTIONS, SMALL_F16
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.run import pipeline

runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, [str(a) for a in args])
    return result.exit_code, result.output


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    cfg = d / "f16.toml"
    cfg.write_text(SMALL_F16 + DESIGN_SECTIONS)
    out = d / "f16.h5"
    code, text = invoke("run", cfg, "-o", out)
    assert code == 0, text
    return cfg, out, text


def test_run_writes_every_stage(run_file):
    _, out, text = run_file
    for stage in ("trim", "linearize", "design", "margins", "write", "total"):
        assert stage in text
    with h5py.File(out) as f:
        for loop in ("pitch", "lateral"):
            assert f[f"design/{loop}/K_I"].shape[:2] == (3, 3)
            assert f[f"margins/{loop}/input_pm_deg"].shape[:2] == (3, 3)
            assert f[f"margins/{loop}/meets_requirements"].dtype == np.int8
        assert "u = u_trim - K_I e_yI" in f["design"].attrs["control_law"]
        # infeasible trims are holes in the design, with the reason
        feas = f["trim/feasible"][()]
        designed = f["design/lateral/designed"][()]
        assert (designed <= feas).all()
        reasons = f["design/lateral/reason"][()]
        trim_reasons = f["trim/reason"][()]
        assert all(r.decode() == "trim infeasible: " + t.decode() for r, t in zip(reasons[feas == 0], trim_reasons[feas == 0]))
        assert np.isnan(f["design/lateral/K_Px"][()][feas == 0]).all()


def test_every_dataset_is_self_describing(run_file):
    """The whole run file (design and margins included): a scale on every axis, units and
    long_name on every variable, no booleans."""
    _, out, _ = run_file

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and not obj.is_scale:
            # a unit, or (mixed-unit arrays, CF: no units) how each element's unit follows from the labels
            assert ("units" in obj.attrs or "element_units" in obj.attrs) and "long_name" in obj.attrs, name
            assert obj.dtype != bool, name
            for dim in obj.dims:
                assert len(dim) == 1, (name, dim)

    with h5py.File(out) as f:
        f.visititems(visit)


def test_design_and_margins_groups_open_in_xarray(run_file):
    _, out, _ = run_file
    ds = xr.open_dataset(out, engine="h5netcdf", group="design/lateral")
    assert ds["K_Px"].dims == ("altitude", "airspeed", "loop_input", "loop_state")
    assert list(ds["loop_state"].values) == ["beta", "p", "r"]
    assert list(ds["loop_input_units"].values) == ["deg", "deg"]
    m = xr.open_dataset(out, engine="h5netcdf", group="margins/lateral")
    assert m["input_gm_lower_db"].dims == ("altitude", "airspeed", "loop_input")
    assert m["multiloop_input_disk_margin"].dims == ("altitude", "airspeed")


def test_staged_commands_match_run(run_file, tmp_path):
    cfg, out_run, _ = run_file
    staged = tmp_path / "staged.h5"
    assert invoke("trim", cfg, "-o", staged, "--quiet")[0] == 0
    code, text = invoke("design", staged)
    assert code == 0, text
    code, text = invoke("margins", staged)
    assert code == 0, text
    with h5py.File(out_run) as a, h5py.File(staged) as b:
        for name in ("design/lateral/K_I", "design/pitch/K_Px", "margins/lateral/input_pm_deg", "margins/pitch/output_gm_lower_db"):
            np.testing.assert_array_equal(a[name][()], b[name][()])


def test_design_rerun_replaces_and_margins_need_design(run_file, tmp_path, write_config):
    cfg, _, _ = run_file
    staged = tmp_path / "s.h5"
    invoke("trim", cfg, "-o", staged, "--quiet")
    code, text = invoke("margins", staged)
    assert code == 1 and "no /design group" in text
    only_pitch = write_config(SMALL_F16 + DESIGN_SECTIONS.split("[[design]]\nname = \"lateral\"")[0])
    assert invoke("design", staged)[0] == 0
    code, text = invoke("design", staged, "--config", only_pitch)
    assert code == 0, text
    with h5py.File(staged) as f:
        # a stage replaces exactly the groups it recomputes: 'lateral' is kept (issue 13)
        assert sorted(f["design"]) == ["lateral", "pitch"]
        # provenance: the design records the config it was made with, not the root one
        assert f["design"].attrs["config"] == only_pitch.read_text()
        assert f["design/pitch"].attrs["config"] == only_pitch.read_text()
        assert f["design/lateral"].attrs["config"] == f.attrs["config"]
        assert f.attrs["config"] != only_pitch.read_text()


@pytest.mark.parametrize(
    "change, message",
    [
        (("integral = [10.0]", "integral = [10.0, 1.0]"), "design[0].weights.integral"),
        (('outputs = ["nz"]', 'outputs = ["nzz"]'), "design[0].outputs[0]"),
        (('type = "first_order", time_constants = [0.5] }', 'type = "third_order" }'), "design[0].reference_model.type"),
        (("time_constant = 0.0495", "time_constant = -1.0"), "margins.actuators.elevator.time_constant"),
    ],
)
def test_design_config_errors_are_one_line(write_config, tmp_path, change, message):
    cfg = write_config((SMALL_F16 + DESIGN_SECTIONS).replace(*change, 1))
    code, text = invoke("run", cfg, "-o", tmp_path / "o.h5", "--quiet")
    assert code == 1 and message in text, text
    assert "Traceback" not in text and text.strip().count("\n") == 0


def test_design_from_external_linear_models(tmp_path, write_config):
    """A user brings lateral linear models from elsewhere; the gains must equal R^-1 B~' P with P
    from scipy's CARE on the extended system assembled here (plant + first-order reference +
    integrators, 30.14-30.21)."""
    rng = np.random.default_rng(3)
    A = np.array([[-0.3, 0.05, -1.0], [-20.0, -3.0, 0.8], [4.0, -0.1, -0.4]])
    B = np.array([[0.0, 0.03], [-10.0, 2.0], [-0.5, -3.0]])
    shape = (2, 3)
    As = np.broadcast_to(A, (*shape, 3, 3)) * (1 + 0.1 * rng.standard_normal((*shape, 1, 1)))
    Bs = np.broadcast_to(B, (*shape, 3, 2)).copy()
    As = As.copy()
    As[1, 2] = np.nan  # a point without a model: a hole
    text = """
[[design]]
name = "lat"
states = ["beta", "p", "r"]
inputs = ["ail", "rud"]
outputs = ["p", "beta"]
reference_model = { type = "first_order", time_constants = [0.5, 2.0] }
[design.weights]
integral = [4.0, 9.0]
state = [0.0, 1.0, 1.0]
input = [1.0, 2.0]
"""
    path = tmp_path / "ext.h5"
    pipeline.write_linear_models(path, [("altitude", [0.0, 1.0], "m"), ("airspeed", [1.0, 2.0, 3.0], "m/s")],
                                 ["beta", "p", "r"], ["ail", "rud"], As, Bs, config_text=text)
    code, out = invoke("design", path)
    assert code == 0, out
    with h5py.File(path) as f:
        KI, KPx, KPr = f["design/lat/K_I"][()], f["design/lat/K_Px"][()], f["design/lat/K_Pxref"][()]
        designed = f["design/lat/designed"][()]
    assert designed.tolist() == [[1, 1, 1], [1, 1, 0]]
    Cp = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    Aref = -np.diag([2.0, 0.5])  # B_ref enters only the command path, not K
    Q = np.diag([4.0, 9.0, 0.0, 1.0, 1.0, 0.0, 0.0])
    R = np.diag([1.0, 2.0])
    for i in range(2):
        for j in range(3):
            if not designed[i, j]:
                continue
            At = np.zeros((7, 7))
            At[0:2, 2:5] = Cp
            At[0:2, 5:7] = -np.eye(2)
            At[2:5, 2:5] = As[i, j]
            At[5:7, 5:7] = Aref
            Bt = np.zeros((7, 2))
            Bt[2:5] = Bs[i, j]
            P = scipy.linalg.solve_continuous_are(At, Bt, Q, R)
            K = np.linalg.solve(R, Bt.T @ P)
            # CARE solutions agree to ~1e-10 relative for this well-conditioned problem
            np.testing.assert_allclose(np.hstack([KI[i, j], KPx[i, j], KPr[i, j]]), K, rtol=1e-8, atol=1e-10)
    assert np.isnan(KI[1, 2]).all()


def test_progress_of_a_one_chunk_run_does_not_jump(tmp_path):
    """A run of one chunk (the bundled configs' size) reports its stages, not just 0 and the total."""
    from conftest import DESIGN_SECTIONS, SMALL_F16

    cfg = pipeline.parse_config(SMALL_F16 + DESIGN_SECTIONS)
    calls: list[tuple[int, int]] = []
    pipeline.run(cfg, tmp_path / "p.h5", progress=lambda done, total: calls.append((done, total)), workers=1)
    done = [d for d, _ in calls]
    total = calls[-1][1]
    assert total == 9 and done[0] == 0 and done[-1] == total
    assert done == sorted(done)  # never backwards
    assert any(0 < d < total for d in done), calls  # trim and design finished are reported on the way

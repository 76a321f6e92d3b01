"""The README's "linear models from elsewhere" path end to end: ``write_linear_models`` -> design
-> margins -> lookup, export-c and check all accept the file (trim values default to zero, the
deviation coordinates of the linear models)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DESIGN_SECTIONS, SMALL_F16
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.errors import SchedgenError
from schedgen.run import pipeline
from schedgen.schedule.lookup import open_schedule

runner = CliRunner()


@pytest.fixture(scope="module")
def external(tmp_path_factory):
    """F-16 linear models computed here, then handed over as if they came from elsewhere."""
    d = tmp_path_factory.mktemp("ext")
    env = pipeline.trim_envelope(pipeline.parse_config(SMALL_F16))
    path = d / "mine.h5"
    units = dict(env.units)
    pipeline.write_linear_models(path, axes=[(n, v, u) for n, v, u in env.axes], states=env.states, inputs=env.inputs,
                                 A=env.A, B=env.B, outputs=env.outputs, C=env.C, D=env.D,
                                 feasible=env.feasible, units=units, config_text=DESIGN_SECTIONS)
    for cmd in ("design", "margins"):
        r = runner.invoke(app, [cmd, str(path)])
        assert r.exit_code == 0, r.output
    return env, path, d


def test_lookup_reads_it(external):
    env, path, _ = external
    sched = open_schedule(path)
    assert sched.model == "external"
    g = sched.lookup("lateral", altitude=20000.0, airspeed=400.0)
    np.testing.assert_array_equal(g.u_trim, 0.0)
    np.testing.assert_array_equal(g.x_trim, 0.0)
    assert np.isfinite(g.K_Px).all() and g.K_Px.shape == (2, 3)
    r = runner.invoke(app, ["lookup", str(path), "--loop", "pitch", "--altitude", "20000", "--airspeed", "400"])
    assert r.exit_code == 0, r.output
    assert "K_Px" in r.output


def test_export_c_and_check_accept_it(external):
    _, path, d = external
    r = runner.invoke(app, ["export-c", str(path), "-o", str(d / "gains.h")])
    assert r.exit_code == 0, r.output
    assert "schedgen_lateral_lookup" in (d / "gains.h").read_text()
    r = runner.invoke(app, ["check", str(path)])
    assert r.exit_code in (0, 3), r.output  # ran: pass or failing cells, never an error
    assert "cells checked" in r.output and "error" not in r.output


def test_external_check_uses_interpolated_plants(external):
    """At a cell centre the external check sees the mean of the corner plants; with the gains of
    the cell's corner designs also averaged, its closed-loop eigenvalues are those of that
    independently assembled loop."""
    from schedgen.analysis.check import check_schedule

    env, path, _ = external
    res = check_schedule(path, loops=["pitch"])
    lc = res.loop("pitch")
    assert lc.cells, "no fully designed cell"
    import h5py

    with h5py.File(path) as f:
        g = f["design/pitch"]
        Ap, Bp, Cp, Dp, KI, KPx = (g[k][()] for k in ("A_p", "B_p", "C_p", "D_p", "K_I", "K_Px"))
    for cell in lc.cells[:3]:
        i, j = cell.index
        mean = lambda a: (a[i, j] + a[i + 1, j] + a[i, j + 1] + a[i + 1, j + 1]) / 4  # noqa: E731
        A, B, C, D, K1, K2 = (mean(a) for a in (Ap, Bp, Cp, Dp, KI, KPx))
        p, n = C.shape
        At = np.zeros((p + n, p + n))
        At[:p, p:], At[p:, p:] = C, A
        Acl = At - np.vstack([D, B]) @ np.hstack([K1, K2])
        # the same matrices, assembled in another order: agreement to round-off
        assert cell.max_real == pytest.approx(np.linalg.eigvals(Acl).real.max(), rel=1e-9, abs=1e-12)


def test_bad_trim_values_are_one_line_errors(tmp_path):
    A = np.tile(-np.eye(2), (2, 2, 1, 1))
    B = np.ones((2, 2, 2, 1))
    axes = [("altitude", [0.0, 1.0], "m"), ("airspeed", [1.0, 2.0], "m/s")]
    with pytest.raises(SchedgenError, match="u_trim is not finite"):
        pipeline.write_linear_models(tmp_path / "x.h5", axes, ["a", "b"], ["d"], A, B, u_trim=np.full((2, 2, 1), np.nan))
    with pytest.raises(SchedgenError, match=r"x_trim has shape \(3,\)"):
        pipeline.write_linear_models(tmp_path / "x.h5", axes, ["a", "b"], ["d"], A, B, x_trim=np.zeros(3))
    assert not (tmp_path / "x.h5").exists()

"""schedgen plot: the PNGs are written (non-trivial size, PNG signature), with and without /margins,
for 2-D and 3-D grids; a missing matplotlib is one clear line."""

from __future__ import annotations

import sys

import pytest
from conftest import SMALL, SMALL_3D, build_schedule
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.errors import SchedgenError
from schedgen.run import pipeline

pytest.importorskip("matplotlib")
runner = CliRunner()

MARGINS = """
[margins]
requirements = { gain_margin_db = 6.0, phase_margin_deg = 45.0 }
[margins.actuators]
aileron = { type = "first_order", time_constant = 0.0495 }
"""


@pytest.fixture(scope="module")
def with_margins(tmp_path_factory):
    path = build_schedule(tmp_path_factory.mktemp("plot"), SMALL + MARGINS)
    env = pipeline.read_envelope(path)
    loops, spec = pipeline.parse_analysis(env.config_text, env)
    designs = pipeline.read_designs(path, env, loops)
    pipeline.write_margins(path, env, designs, pipeline.margins_envelope(designs, spec), spec)
    return path


def _png(p):
    assert p.is_file() and p.stat().st_size > 10_000, p
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_written(with_margins, tmp_path):
    from schedgen.export.plot import plot_schedule

    out = tmp_path / "plots"
    written = plot_schedule(with_margins, out)
    names = sorted(p.name for p in written)
    assert names == ["envelope.png", "gains_lateral.png", "gains_pitch.png", "margins_lateral.png", "margins_pitch.png"]
    for p in written:
        _png(p)


def test_plots_3d_slice_and_cli(tmp_path):
    path = build_schedule(tmp_path, SMALL_3D)
    r = runner.invoke(app, ["plot", str(path), "-o", str(tmp_path / "p3"), "--loop", "pitch"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "p3").iterdir()) == ["envelope.png", "gains_pitch.png"]
    for p in (tmp_path / "p3").iterdir():
        _png(p)
    r = runner.invoke(app, ["plot", str(path), "-o", str(tmp_path / "p4"), "--loop", "yaw"])
    assert r.exit_code == 1 and "available loops" in r.output


def test_missing_matplotlib(with_margins, tmp_path, monkeypatch):
    from schedgen.export.plot import plot_schedule

    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(SchedgenError, match=r"pip install schedgen\[plot\]"):
        plot_schedule(with_margins, tmp_path / "none")
    r = runner.invoke(app, ["plot", str(with_margins), "-o", str(tmp_path / "none")])
    assert r.exit_code == 1 and r.output.strip() == "error: plot: matplotlib is not installed; pip install schedgen[plot]"

"""schedgen plot: the PNGs are written (non-trivial size, PNG signature), with and without /margins,
for 2-D and 3-D grids, and at one flight condition (--at); a missing matplotlib is one clear line."""

from __future__ import annotations

import shutil
import sys

import pytest
from conftest import SMALL, build_schedule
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
def schedules(tmp_path_factory):
    """The SMALL schedule with /margins, and its copy before the margins stage (the same name in
    another directory, for the tests that need no margin figure, the costliest to draw)."""
    d = tmp_path_factory.mktemp("plot")
    path = build_schedule(d, SMALL + MARGINS)
    (d / "no_margins").mkdir()
    shutil.copyfile(path, d / "no_margins" / path.name)
    env = pipeline.read_envelope(path)
    loops, spec = pipeline.parse_analysis(env.config_text, env)
    designs = pipeline.read_designs(path, env, loops)
    pipeline.write_margins(path, env, designs, pipeline.margins_envelope(designs, spec), spec)
    return path, d / "no_margins" / path.name


@pytest.fixture(scope="module")
def with_margins(schedules):
    return schedules[0]


@pytest.fixture(scope="module")
def no_margins(schedules):
    return schedules[1]


@pytest.fixture(scope="module")
def plotted(with_margins, tmp_path_factory):
    """Every figure of ``with_margins``, drawn once (by forked workers on a multi-core machine)."""
    from schedgen.export.plot import plot_schedule

    return plot_schedule(with_margins, tmp_path_factory.mktemp("plots"))


def _png(p):
    assert p.is_file() and p.stat().st_size > 10_000, p
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_written(plotted):
    names = sorted(p.name for p in plotted)
    assert names == ["envelope.png", "gains_lateral.png", "gains_pitch.png", "margins_lateral.png", "margins_pitch.png"]
    for p in plotted:
        _png(p)


def test_figures_drawn_in_parallel_equal_serial_ones(with_margins, no_margins, plotted, tmp_path, monkeypatch):
    """Forked workers draw the same bytes as this process, in the same order; a job's error reaches
    the caller as itself (render_all's contract: the jobs are independent)."""
    from schedgen.export import plot as plot_mod
    from schedgen.export.figures import render_all

    loops = list(plot_mod._File(with_margins).loops)
    assert [p.name for p in plotted] == ["envelope.png"] + [f"{k}_{n}.png" for n in loops for k in ("gains", "margins")]
    monkeypatch.setattr(plot_mod, "render_all", lambda jobs: [job() for job in jobs])
    # drawn serially: the cheaper loop, from the copy without margins (the same envelope and gains)
    ser = plot_mod.plot_schedule(no_margins, tmp_path / "ser", loops=["pitch"])
    assert [p.name for p in ser] == ["envelope.png", "gains_pitch.png"]
    par = {p.name: p for p in plotted}
    for b in ser:
        assert par[b.name].read_bytes() == b.read_bytes(), b.name

    def bad():
        raise SchedgenError("plot: job 2 failed")

    assert render_all([lambda: 1, lambda: [2], lambda: None], workers=2) == [1, [2], None]
    with pytest.raises(SchedgenError, match="job 2 failed"):
        render_all([lambda: 1, bad, lambda: 3], workers=2)


def test_plots_3d_slice_and_cli(small_3d_schedule, tmp_path):
    path = small_3d_schedule
    r = runner.invoke(app, ["plot", str(path), "-o", str(tmp_path / "p3"), "--loop", "pitch"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "p3").iterdir()) == ["envelope.png", "gains_pitch.png"]
    for p in (tmp_path / "p3").iterdir():
        _png(p)
    r = runner.invoke(app, ["plot", str(path), "-o", str(tmp_path / "p4"), "--loop", "yaw"])
    assert r.exit_code == 1 and "available loops" in r.output


def test_holes_without_at_is_a_usage_error(with_margins, tmp_path):
    """--holes only changes the --at point plots: alone it was silently ignored."""
    r = runner.invoke(app, ["plot", str(with_margins), "-o", str(tmp_path / "h"), "--holes", "nearest"])
    assert r.exit_code == 2 and "--holes nearest applies to the --at point plots only" in r.output
    assert not (tmp_path / "h").exists()
    r = runner.invoke(app, ["plot", str(with_margins), "-o", str(tmp_path / "h"), "--at", "altitude=10000"])
    assert r.exit_code == 1 and "error: plot --at: " in r.output and "missing ['airspeed']" in r.output  # was 'lookup:'


def test_missing_matplotlib(with_margins, tmp_path, monkeypatch):
    from schedgen.export.plot import plot_schedule

    for mod in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(SchedgenError, match=r"pip install schedgen\[plot\]"):
        plot_schedule(with_margins, tmp_path / "none")
    r = runner.invoke(app, ["plot", str(with_margins), "-o", str(tmp_path / "none")])
    assert r.exit_code == 1 and r.output.strip() == "error: plot: matplotlib is not installed; pip install schedgen[plot]"


def test_plot_at_flight_condition(no_margins, tmp_path):
    """--at adds the point plots to the schedule's (a file without /margins: no margin map)."""
    out = tmp_path / "at"
    r = runner.invoke(app, ["plot", str(no_margins), "-o", str(out), "--loop", "pitch",
                            "--at", "altitude=10000,airspeed=450"])
    assert r.exit_code == 0, r.output
    names = sorted(p.name for p in out.iterdir())
    assert names == ["bode_pitch.png", "envelope.png", "gains_pitch.png", "nichols_pitch.png", "step_pitch.png"]
    for p in out.iterdir():
        _png(p)
    # a hole: the CLI suggests its own option, not the Python keyword
    r = runner.invoke(app, ["plot", str(no_margins), "-o", str(out), "--at", "altitude=40000,airspeed=150"])
    assert r.exit_code == 1 and "--holes nearest" in r.output and "holes='nearest'" not in r.output
    assert "Traceback" not in r.output
    assert sorted(p.name for p in out.iterdir()) == names  # nothing drawn for the failing point


def test_plot_at_a_hole_with_nearest(with_margins, tmp_path):
    from schedgen.export.point import plot_point
    from schedgen.schedule.gains import HoleFilledWarning

    with pytest.warns(HoleFilledWarning):
        written = plot_point(with_margins, tmp_path, {"altitude": 40000.0, "airspeed": 150.0}, ["pitch"], holes="nearest")
    assert len(written) == 3


def test_plot_point_simulator_hook(with_margins, tmp_path):
    """The ``simulate`` hook replaces the linear step responses (what a nonlinear simulator plugs into)."""
    import numpy as np

    from schedgen.export.point import plot_point

    calls = []

    def fake(models, t, k):
        calls.append(k)
        return {y: np.tanh(t) for y in models.outputs}

    written = plot_point(with_margins, tmp_path, {"altitude": 0.0, "airspeed": 550.0}, ["lateral"], simulate=fake)
    assert calls == [0, 1] and {p.name for p in written} == {"bode_lateral.png", "nichols_lateral.png", "step_lateral.png"}


def test_plots_are_written_atomically(no_margins, tmp_path, monkeypatch):
    """A failure while rendering leaves neither a partial PNG nor a temporary file."""
    from matplotlib.figure import Figure

    from schedgen.export.plot import plot_schedule

    def boom(self, *a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Figure, "savefig", boom)
    out = tmp_path / "atomic"
    with pytest.raises(RuntimeError):
        plot_schedule(no_margins, out)
    assert list(out.iterdir()) == []


def test_margin_failures_marked(with_margins):
    """The panel counts exactly the nodes whose stored value misses the requirement."""
    import h5py
    import numpy as np

    from schedgen.export.figures import matplotlib_classes
    from schedgen.export.plot import _File, _margin_panel

    Figure, _ = matplotlib_classes()
    F = _File(with_margins)
    with h5py.File(with_margins) as f:
        pm = f["margins/lateral/input_pm_deg"][()][..., 0]
        req = f["margins"].attrs["phase_margin_requirement_deg"]
    ax = Figure().add_subplot(1, 1, 1)
    n = _margin_panel(ax, F, pm, "pm", "deg", "pm", legend=False)
    assert n == int((np.isfinite(pm) & (np.abs(pm) < req)).sum())

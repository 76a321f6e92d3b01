"""schedgen check: a healthy schedule passes between its nodes; a schedule made unstable on purpose
(one node's K_I and K_Px scaled by -10 in a copy) is caught in exactly the cells that node touches."""

from __future__ import annotations

import shutil

import h5py
import pytest
from typer.testing import CliRunner

from schedgen.analysis.check import check_schedule, format_report
from schedgen.cli import app
from schedgen.errors import LookupError_, ScheduleFileError

runner = CliRunner()


@pytest.fixture(scope="module")
def small(small_schedule):
    return small_schedule  # read only here (copied where changed)


@pytest.fixture
def broken(small, tmp_path):
    """A copy where the pitch design at node (altitude 0, airspeed 550) has K_I, K_Px scaled by -10."""
    path = tmp_path / "broken.h5"
    shutil.copyfile(small, path)
    with h5py.File(path, "r+") as f:
        for k in ("K_I", "K_Px"):
            ds = f[f"design/pitch/{k}"]
            a = ds[()]
            a[0, 2] *= -10.0
            ds[...] = a
    return path


def test_healthy_schedule_passes(small):
    res = check_schedule(small)
    assert res.ok
    for lc in res.loops:
        # 2 x 3 cells; the 3 with a hole at a corner (slow, high) are skipped
        assert len(lc.cells) == 3 and lc.skipped == 3
        assert all(c.status == "ok" and c.max_real < 0 for c in lc.cells)
        assert {c.index for c in lc.cells} == {(0, 1), (0, 2), (1, 2)}
        for c in lc.cells:
            assert c.margins["input_pm_deg"].shape == (len(lc.inputs),)
    c = res.loop("pitch").cells[0]
    assert c.centre == {"altitude": 10000.0, "airspeed": 450.0}
    assert format_report(res)[-1] == "check: all checked cells pass"


def test_destabilized_node_is_found(broken):
    res = check_schedule(broken)
    assert not res.ok
    pitch = res.loop("pitch")
    bad = {c.index: c for c in pitch.failing}
    # node (0, 2) is a corner of cells (0, 1) and (0, 2) only
    assert set(bad) == {(0, 1), (0, 2)}
    for c in bad.values():
        assert c.status == "unstable" and c.max_real > 0
        assert c.corners_meet is False  # the node itself is bad too
    assert [c.status for c in pitch.cells if c.index == (1, 2)] == ["ok"]
    assert res.loop("lateral").failing == []
    text = "\n".join(format_report(res))
    assert "UNSTABLE cell altitude 0-20000 ft x airspeed 350-550 ft/s (centre altitude=10000, airspeed=450)" in text


def test_cli_check_exit_codes(small, broken, tmp_path):
    r = runner.invoke(app, ["check", str(small)])
    assert r.exit_code == 0, r.output
    assert "loop 'lateral': 3 cells checked" in r.output
    r = runner.invoke(app, ["check", str(broken), "--loop", "pitch"])
    assert r.exit_code == 3, r.output
    assert "UNSTABLE cell" in r.output and "check: 2 cell(s) fail" in r.output
    junk = tmp_path / "junk.h5"
    junk.write_text("junk")
    r = runner.invoke(app, ["check", str(junk)])
    assert r.exit_code == 1 and r.output.startswith("error: ") and r.output.count("\n") == 1
    assert "Traceback" not in r.output


def test_check_errors(small, tmp_path):
    with pytest.raises(LookupError_, match="available loops"):
        check_schedule(small, loops=["yaw"])
    with pytest.raises(ScheduleFileError):
        check_schedule(tmp_path / "missing.h5")
    stricter = tmp_path / "strict.toml"
    stricter.write_text("[margins]\nrequirements = { gain_margin_db = 6.0, phase_margin_deg = 89.0 }\n")
    res = check_schedule(small, config=stricter)
    assert res.requirement == (6.0, 89.0)
    assert any(c.status == "margins" for lc in res.loops for c in lc.cells)

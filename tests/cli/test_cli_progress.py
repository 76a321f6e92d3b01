"""CLI ergonomics: progress (rich bar on a terminal, plain carriage-return-free lines in logs), help
texts rendered as written, choices listed, summary tables."""

from __future__ import annotations

import io
import re

import pytest

from conftest import SMALL_F16
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.cli.progress import StageProgress

runner = CliRunner()


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_when_not_a_terminal():
    out = io.StringIO()
    p = StageProgress("trim", stream=out, interval=0.0)
    for done in (0, 10, 50, 144):
        p(done, 144)
    p(144, 144)  # after the end: nothing more
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert lines[0] == "trim: 0/144 points"
    assert re.fullmatch(r"trim: 144/144 points \(100 %, \d+ points/s, [\d.]+ s elapsed, ETA 0 s\)", lines[-1])
    assert len(lines) == 5  # start, 0, 10, 50, 144: every call at interval 0, none after the end


def test_rich_bar_on_a_terminal():
    out = _Terminal()
    with StageProgress("run (trim)", stream=out) as p:
        p(0, 100)
        p(40, 100)
        p(100, 100)
    text = out.getvalue()
    assert "run (trim)" in text and "100/100" in text and "points/s" in text


def test_quiet_draws_nothing():
    out = io.StringIO()
    p = StageProgress("trim", quiet=True, stream=out)
    p(0, 10)
    p(10, 10)
    assert out.getvalue() == ""


def test_cli_run_progress_and_table(write_config, tmp_path):
    cfg = write_config(SMALL_F16)
    r = runner.invoke(app, ["run", str(cfg), "-o", str(tmp_path / "o.h5"), "-j", "1"])
    assert r.exit_code == 0, r.output
    assert "\r" not in r.output
    assert "run (trim, linearize): 0/9 points" in r.output and "run (trim, linearize): 9/9 points (100 %" in r.output
    # the stage summary is a table with a header row
    assert re.search(r"stage\s+time \(s\)\s+points\s+points/s", r.output)


def test_help_renders_as_written_and_lists_choices():
    r = runner.invoke(app, ["design", "--help"], terminal_width=200)
    assert "Config whose [[design]]/[margins] replace" in r.output
    r = runner.invoke(app, ["lookup", "--help"], terminal_width=200)
    assert "linear|nearest|cubic" in r.output and "error|nearest" in r.output and "clamp|error" in r.output
    r = runner.invoke(app, ["run", "--help"], terminal_width=200)
    assert "schedgen[dask]" in r.output and "\\[" not in r.output
    r = runner.invoke(app, ["plot", "--help"], terminal_width=200)
    assert "schedgen[plot]" in r.output and "--at" in r.output


def test_hole_errors_name_the_cli_option_and_warnings_are_one_line(tmp_path):
    from conftest import SMALL, build_schedule

    path = build_schedule(tmp_path, SMALL)
    r = runner.invoke(app, ["lookup", str(path), "--loop", "pitch", "--altitude", "40000", "--airspeed", "160"])
    assert r.exit_code == 1 and "use --holes nearest" in r.output and "holes='nearest'" not in r.output
    assert r.output.strip().count("\n") == 0
    r = runner.invoke(app, ["lookup", str(path), "--loop", "pitch", "--altitude", "40000", "--airspeed", "160",
                            "--holes", "nearest"])
    assert r.exit_code == 0 and "note: used filled hole" in r.output
    assert "Warning" not in r.output and ".py:" not in r.output  # no raw Python warning with its source line


TABLES = [
    ("stages", ["stage", "time (s)", "points", "points/s"],
     [["trim", "0.018", "1", "54"], ["compute (wall)", "0.089", "1", "11"]], (1, 2, 3), "stage times are summed over workers"),
    ("why points are infeasible", ["points", "reason"], [["3", "no trim: residual 0.02 with throttle 1 at limit"]], (), None),
    ("empty", ["a", "b"], [], (1,), "nothing"),
    ("a title far longer than the narrow table under it", ["x"], [["1"]], (), None),  # rich wraps it
    ("wide", ["reason"], [["x" * 250]], (), None),  # rich folds it at 200
    ("unicode", ["name"], [["β, φ"]], (), None),
]


@pytest.mark.parametrize("table", TABLES, ids=[t[0][:10] for t in TABLES])
def test_plain_table_is_what_rich_prints_off_a_terminal(table, monkeypatch, capsys):
    """Off a terminal a summary table is written without importing rich; it must be rich's own
    rendering (oracle: rich itself, forced by disabling the plain path), or rich renders it."""
    from schedgen.cli import progress

    title, header, rows, numeric, caption = table
    progress.print_table(title, header, rows, numeric=numeric, caption=caption)
    ours = capsys.readouterr().out
    monkeypatch.setattr(progress, "_plain_table", lambda *a: None)
    progress.print_table(title, header, rows, numeric=numeric, caption=caption)
    assert ours == capsys.readouterr().out

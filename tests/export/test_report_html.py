"""``schedgen report``: one self-contained HTML page, rendered in a real browser (headless Chromium
from Debian's packages, which .ci/run installs): the screenshot is not blank, the console shows no
error and every inline image decodes (counted by the page's own script in ``data-images-ok``)."""

from __future__ import annotations

import base64
import re
import shutil
import subprocess

import pytest
from conftest import SMALL, build_schedule
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.run import pipeline

pytest.importorskip("matplotlib")
runner = CliRunner()

MARGINS = """
[margins]
requirements = { gain_margin_db = 6.0, phase_margin_deg = 60.0 }
[margins.actuators]
aileron = { type = "first_order", time_constant = 0.0495 }
"""

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--enable-logging=stderr", "--v=0"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    path = build_schedule(d, SMALL + MARGINS)
    env = pipeline.read_envelope(path)
    loops, spec = pipeline.parse_analysis(env.config_text, env)
    designs = pipeline.read_designs(path, env, loops)
    pipeline.write_margins(path, env, designs, pipeline.margins_envelope(designs, spec), spec)
    out = d / "report.html"
    r = runner.invoke(app, ["report", str(path), "-o", str(out), "--loop", "pitch", "--at", "altitude=10000,airspeed=450"])
    assert r.exit_code == 0, r.output
    return path, out


def test_self_contained(report):
    path, out = report
    page = out.read_text()
    assert page.startswith("<!DOCTYPE html>")
    # no external resource of any kind
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:)""", page)
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(images) == 1 + 2 + 3  # envelope; gains + margins of the loop; Bode, Nichols, step
    for data in images:
        assert base64.b64decode(data)[:8] == b"\x89PNG\r\n\x1a\n"
    # provenance: the file's own digest and the config text
    import hashlib

    assert hashlib.sha256(path.read_bytes()).hexdigest() in page
    assert "reference_model" in page and "config_sha256" in page
    # requirement failures as a table (PM 60 deg is missed somewhere on this grid), numbers unmasked
    assert "Requirement failures" in page
    assert re.search(r"<td>phase margin -?\d+\.\d+ deg at \d", page), "failures with their numbers and frequency"


def test_renders_in_chromium(report, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium not installed (Debian package chromium; .ci/run installs it)")
    _, out = report
    shot = tmp_path / "shot.png"
    base = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    r = subprocess.run([*base, "--window-size=1280,2400", f"--screenshot={shot}", out.as_uri()],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0 and shot.is_file(), r.stderr[-2000:]
    console = [line for line in r.stderr.splitlines() if ":CONSOLE" in line]
    assert console == [], console
    from matplotlib.image import imread

    img = imread(shot)[..., :3]
    assert img.shape[0] >= 2000 and img.shape[1] >= 1200
    # not blank: plenty of non-white pixels and some colour (the plots)
    non_white = (img < 0.9).any(axis=-1).mean()
    coloured = (img.max(axis=-1) - img.min(axis=-1) > 0.3).mean()
    assert non_white > 0.01 and coloured > 0.001, (non_white, coloured)  # a blank page has 0 and 0
    # every inline image decoded in the browser (the page's script counts them once loaded)
    r = subprocess.run([*base[:-1], f"--user-data-dir={tmp_path / 'profile2'}", "--dump-dom", out.as_uri()],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    n_images = len(re.findall(r"<img ", out.read_text()))
    assert f'data-images-ok="{n_images}"' in r.stdout
    assert not [line for line in r.stderr.splitlines() if ":CONSOLE" in line]


def test_report_errors(report, tmp_path):
    path, _ = report
    r = runner.invoke(app, ["report", str(path), "-o", str(tmp_path / "no" / "r.html")])
    assert r.exit_code == 1 and "does not exist" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["report", str(path), "-o", str(tmp_path / "r.html"), "--loop", "yaw"])
    assert r.exit_code == 1 and "available loops" in r.output
    assert not (tmp_path / "r.html").exists()
    assert list(tmp_path.iterdir()) == []  # no temporary files left behind


def test_report_output_is_a_directory(report, tmp_path):
    path, _ = report
    r = runner.invoke(app, ["report", str(path), "-o", str(tmp_path)])
    assert r.exit_code == 1 and "is a directory" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["report", str(path), "-o", str(tmp_path / "r.html"), "--at", "altitude=abc"])
    assert r.exit_code == 2 and r.output.startswith("error: report: --at altitude: got 'abc'")  # a usage error

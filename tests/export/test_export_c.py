"""export-c: the generated C99 header compiles cleanly and returns the Python lookup's gains.

The C program reads query points from stdin and prints the flags and every output with %.17g.
Oracle: ``Schedule.lookup(method="linear", holes="nearest")`` at random points inside and outside
the grid, through holes, and at nodes. Tolerance 1e-12 relative to the largest |table value| of
the field: the header's tables are the lookup's own filled tables printed with 17 significant
digits (an exact round trip), and both sides form the same weighted sum of the same corner
values in the same order, so the only possible difference is rounding (e.g. an FMA contraction
by the C compiler): a few ulp of the largest corner term, 1e-16 relative, far below 1e-12.
"""

from __future__ import annotations

import shutil
import subprocess
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

from schedgen.cli import app
from schedgen.export.c import C_FIELDS, export_c
from schedgen.schedule import HoleFilledWarning, open_schedule

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")
runner = CliRunner()


def _program(sched, loop: str) -> str:
    P = f"SCHEDGEN_{loop.upper()}"
    D = len(sched.axes)
    decl = "\n".join(f"    double {k}[{P}_{k.upper()}_SIZE + 1];" for k in C_FIELDS)
    prints = "\n".join(f"        for (k = 0; k < {P}_{k.upper()}_SIZE; ++k) printf(\" %.17g\", {k}[k]);" for k in C_FIELDS)
    scan = " ".join(["%lf"] * D)
    refs = ", ".join(f"&q[{d}]" for d in range(D))
    args = ", ".join(f"q[{d}]" for d in range(D))
    return f"""#include <stdio.h>
#include "gains.h"
int main(void)
{{
    double q[{D}];
{decl}
    int k;
    while (scanf("{scan}", {refs}) == {D}) {{
        int flags = schedgen_{loop}_lookup({args}, {", ".join(C_FIELDS)});
        printf("%d", flags);
{prints}
        printf("\\n");
    }}
    return 0;
}}
"""


def _compile(tmp_path, sched, loop):
    src = tmp_path / f"main_{loop}.c"
    src.write_text(_program(sched, loop))
    exe = tmp_path / f"main_{loop}"
    r = subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", str(exe), str(src)],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return exe


def _queries(sched, n, rng):
    cols = []
    for a in sched.axes:
        v = sched.breakpoints[a]
        span = v[-1] - v[0]
        q = rng.uniform(v[0] - 0.1 * span, v[-1] + 0.1 * span, n)  # ~17% outside: clamping
        q[: len(v)] = v  # some exact breakpoints too
        cols.append(q)
    return np.column_stack(cols)


def _agree(tmp_path, path, n=400):
    sched = open_schedule(path)
    rng = np.random.default_rng(7)
    for loop in sched.loops:
        exe = _compile(tmp_path, sched, loop)
        Q = _queries(sched, n, rng)
        out = subprocess.run([str(exe)], input="\n".join(" ".join(repr(float(x)) for x in row) for row in Q) + "\n",
                             capture_output=True, text=True, check=True).stdout.split("\n")
        rows = [np.array(line.split(), dtype=float) for line in out if line.strip()]
        assert len(rows) == n
        C = np.array(rows)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HoleFilledWarning)
            g = sched.lookup(loop, holes="nearest", **{a: Q[:, d] for d, a in enumerate(sched.axes)})
        flags = C[:, 0].astype(int)
        assert np.array_equal(flags & 1, g.filled.astype(int)), "filled-hole flag"
        assert np.array_equal((flags >> 1) & 1, g.outside.astype(int)), "clamped flag"
        assert (flags & 1).any() and (flags & 2).any()  # the test does exercise both
        at = 1
        L = sched.loop(loop)
        for k in C_FIELDS:
            w = int(np.prod(L.shapes[k]))
            scale = max(1e-300, np.abs(L.filled_nodes(k)).max())
            np.testing.assert_allclose(C[:, at:at + w], g.get(k).reshape(n, w), rtol=0, atol=1e-12 * scale, err_msg=f"{loop}/{k}")
            at += w


def test_header_matches_python_2d(small_schedule, tmp_path):
    path = small_schedule
    export_c(path, tmp_path / "gains.h")
    text = (tmp_path / "gains.h").read_text()
    assert "config sha256" in text and open_schedule(path).config_sha256 in text
    assert "u = u_trim - K_I e_yI" in text and "aileron [deg]" in text
    assert "static const unsigned char schedgen_lateral_designed[12]" in text
    _agree(tmp_path, path)


def test_header_matches_python_3d_cli(small_3d_schedule, tmp_path):
    path = small_3d_schedule
    r = runner.invoke(app, ["export-c", str(path), "-o", str(tmp_path / "gains.h"), "--loop", "lateral"])
    assert r.exit_code == 0, r.output
    text = (tmp_path / "gains.h").read_text()
    assert "schedgen_lateral_lookup(double altitude, double airspeed, double xcg" in text
    assert "schedgen_pitch_" not in text
    sched = open_schedule(path)
    exe = _compile(tmp_path, sched, "lateral")
    assert exe.exists()
    rng = np.random.default_rng(8)
    Q = _queries(sched, 300, rng)
    out = subprocess.run([str(exe)], input="\n".join(" ".join(repr(float(x)) for x in row) for row in Q),
                         capture_output=True, text=True, check=True).stdout.split()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HoleFilledWarning)
        g = sched.lookup("lateral", holes="nearest", altitude=Q[:, 0], airspeed=Q[:, 1], xcg=Q[:, 2])
    per = 1 + sum(int(np.prod(sched.loop("lateral").shapes[k])) for k in C_FIELDS)
    C = np.array(out, dtype=float).reshape(300, per)
    scale = np.abs(sched.loop("lateral").filled_nodes("K_Px")).max()
    np.testing.assert_allclose(C[:, 5:11], g.K_Px.reshape(300, 6), rtol=0, atol=1e-12 * scale)


def test_export_errors(tmp_path):
    junk = tmp_path / "junk.h5"
    junk.write_text("junk")
    r = runner.invoke(app, ["export-c", str(junk), "-o", str(tmp_path / "g.h")])
    assert r.exit_code == 1 and r.output.startswith("error: schedule:") and "Traceback" not in r.output


def test_a_query_within_rounding_of_a_node_next_to_a_hole_is_that_node(small_schedule, tmp_path):
    """An aircraft trimmed at a designed node next to a hole reads its airspeed back a few ulp off
    (the Aerosonde's sqrt(u^2 + v^2 + w^2): 3.6e-15 m/s): Python and C take the node itself (no
    filled hole, no ``holes="error"``), values exactly the stored node's. A query 1e-9 of a cell
    toward the hole does touch it (the snap is only rounding's width, tables.NODE_SNAP)."""
    path = small_schedule
    sched = open_schedule(path)
    loop = "pitch"
    L = sched.loop(loop)
    alt, spd = (sched.breakpoints[a] for a in sched.axes)
    designed = L.designed.reshape(len(alt), len(spd))
    edge = [(i, j, d) for i in range(len(alt)) for j in range(len(spd)) for d in (-1, 1)
            if designed[i, j] and 0 <= j + d < len(spd) and not designed[i, j + d]]
    assert edge  # SMALL has holes beside designed nodes
    Q, expect = [], []
    for i, j, d in edge:
        q = spd[j]
        for _ in range(8):  # 8 ulp toward the hole
            q = np.nextafter(q, np.inf if d > 0 else -np.inf)
        Q.append((alt[i], q))
        expect.append(L.nodes("K_Px").reshape(len(alt), len(spd), -1)[i, j])
    Q = np.array(Q)
    g = sched.lookup(loop, holes="error", altitude=Q[:, 0], airspeed=Q[:, 1])  # would raise on a hole
    assert np.array_equal(g.get("K_Px").reshape(len(Q), -1), np.array(expect))
    export_c(path, tmp_path / "gains.h")
    exe = _compile(tmp_path, sched, loop)
    out = subprocess.run([str(exe)], input="\n".join(f"{float(a)!r} {float(v)!r}" for a, v in Q) + "\n", capture_output=True, text=True, check=True)
    flags = [int(line.split()[0]) for line in out.stdout.split("\n") if line.strip()]
    assert flags == [0] * len(Q)
    i, j, d = edge[0]
    near = spd[j] + d * 1e-9 * abs(spd[j + d] - spd[j])
    with pytest.raises(Exception, match="no design"):
        sched.lookup(loop, holes="error", altitude=np.array([alt[i]]), airspeed=np.array([near]))

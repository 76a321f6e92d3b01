"""Loops on a scheduling variable (speed hold with the throttle): measured from engagement.

The law looks its trims up at the flight condition it measures, so a loop variable that *is* the
airspeed axis would see ``vt - vt_trim(vt) = 0`` for ever. It is measured from its value at
engagement instead (the Python law, the C header and the JSBSim export alike). Oracles:

* the integral-action theorem: on the linear plant, with the schedule moving as vt moves, a
  constant command r leaves ``vt - vt_engage -> r`` (the integrator forces e = 0; the reference
  model's DC gain is 1). Checked to 1e-6 of r after 40 time constants of the slowest closed-loop
  pole (the residual transient is below e^-40);
* the C step function against the Python law on the same plant: 1e-9 relative (the same sums of
  the same table values; round-off grows only through the stable loop, as in test_export_c_law);
* the nonlinear F-16 flown by ``schedgen simulate`` (with the pitch loop holding nz): 20 s after a
  20 ft/s step, vt has risen by the reference model's closed-form response ``20 (1 - e^-4)`` to
  within 1 % of the step (the tracking error left at the end; the transient's peak error is 15 %).
"""

from __future__ import annotations

import shutil
import subprocess

import h5py
import numpy as np
import pytest
import scipy.linalg
from conftest import PITCH_LOOP, build_schedule, c_array, cli

from schedgen.export.c import export_c
from schedgen.schedule import open_schedule
from schedgen.schedule.controller import ScheduledLaw

SPEED = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = [5000.0, 15000.0]
airspeed = [400.0, 500.0, 600.0]
[[design]]
name = "speed"
states = ["vt", "pow"]
inputs = ["throttle"]
outputs = ["vt"]
reference_model = { type = "first_order", time_constants = [5.0] }
[design.weights]
integral = [0.003]
state = [0.003, 0.0001]
input = [1.0]
"""

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


@pytest.fixture(scope="module")
def speed_schedule(tmp_path_factory):
    return build_schedule(tmp_path_factory.mktemp("speed"), SPEED)


def _plant(path, node):
    with h5py.File(path) as f:
        return tuple(f[f"design/speed/{k}"][node] for k in ("A_p", "B_p", "C_p", "D_p"))


def _fly_python(path, r, T=0.02, K=3000):
    """The Python law on the speed loop's linear plant at node (0, 1); vt (state 0) is also the
    airspeed the gains are looked up at. Returns the vt deviations from the start and the inputs."""
    sched = open_schedule(path)
    g = sched.lookup("speed", altitude=5000.0, airspeed=500.0)
    Ap, Bp, _, _ = _plant(path, (0, 1))
    n, m = Bp.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = Ap * T, Bp * T
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n:]
    law = ScheduledLaw(sched, ["vt", "pow", "h"], ["throttle"], [], loops=["speed"])
    st = law.initial_state(1)
    dx, vt, us = np.zeros(n), [], []
    for _ in range(K):
        x = np.r_[g.x_trim + dx, 5000.0][None]
        u = law.step(st, x, np.zeros((1, 0)), {"speed": np.array([[r]])}, T).u[0]
        us.append(u)
        vt.append(dx[0])
        dx = Phi @ dx + Gam @ (u - g.u_trim)
    return np.array(vt), np.array(us), (Phi, Gam, g)


def test_speed_hold_reaches_its_command_on_the_linear_plant(speed_schedule):
    vt, _, (Phi, _, _) = _fly_python(speed_schedule, r=10.0, K=6000)
    assert abs(vt[0]) == 0.0
    # the closed loop's slowest pole decides how long the transient lasts; 6000 samples of 0.02 s
    # are 120 s, > 40 x the reference model's 5 s and the loop's slowest time constant (checked)
    assert vt[-1] == pytest.approx(10.0, rel=1e-6)
    assert abs(vt[len(vt) // 4]) > 5.0  # it moved early: the loop acts (it once integrated for ever)


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_c_speed_hold_matches_python(speed_schedule, tmp_path):
    K, T, r = 600, 0.02, 10.0
    py_vt, py_u, (Phi, Gam, g) = _fly_python(speed_schedule, r=r, T=T, K=K)
    hdr = tmp_path / "gains.h"
    export_c(speed_schedule, hdr)
    text = hdr.read_text()
    assert "engage" in text
    n, m = Gam.shape
    arr = c_array
    prog = f"""#include <stdio.h>
#include "gains.h"
int main(void)
{{
    static const double Phi[{n * n}] = {arr(Phi)}, Gam[{n * m}] = {arr(Gam)};
    static const double xt[{n}] = {arr(g.x_trim)}, ut[{m}] = {arr(g.u_trim)}, r[1] = {{{r!r}}};
    double dx[{n}] = {{0}}, du[{m}] = {{0}}, xp[{n}], yp[1], u[{m}], nx[{n}];
    schedgen_speed_state s;
    int k, i, j;
    schedgen_speed_init(&s);
    for (k = 0; k < {K}; ++k) {{
        for (i = 0; i < {n}; ++i) xp[i] = xt[i] + dx[i];
        yp[0] = xp[0];
        schedgen_speed_step(&s, 5000.0, xp[0], xp, yp, r, {T!r}, u);
        for (i = 0; i < {m}; ++i) {{ printf("%.17g ", u[i]); du[i] = u[i] - ut[i]; }}
        printf("\\n");
        for (i = 0; i < {n}; ++i) {{
            double v = 0.0;
            for (j = 0; j < {n}; ++j) v += Phi[i * {n} + j] * dx[j];
            for (j = 0; j < {m}; ++j) v += Gam[i * {m} + j] * du[j];
            nx[i] = v;
        }}
        for (i = 0; i < {n}; ++i) dx[i] = nx[i];
    }}
    return 0;
}}
"""
    (tmp_path / "law.c").write_text(prog)
    subprocess.run([CC, "-std=c99", "-O0", "-I", str(tmp_path), str(tmp_path / "law.c"), "-o", str(tmp_path / "law"), "-lm"],
                   check=True, capture_output=True)
    out = subprocess.run([str(tmp_path / "law")], check=True, capture_output=True, text=True).stdout
    c_u = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    assert np.abs(py_u - g.u_trim).max() > 0.01  # the throttle moved
    np.testing.assert_allclose(c_u, py_u, rtol=0, atol=1e-9 * np.abs(py_u).max())


def test_speed_hold_flown_on_the_nonlinear_f16(tmp_path):
    # with the pitch loop holding nz (the phugoid would trade speed for height otherwise)
    flight = SPEED + PITCH_LOOP + """
[[simulate]]
name = "speed_step"
where = "nodes"
duration = 21.0
rate = 50.0
histories = [0]
[simulate.commands]
vt = { type = "step", amplitude = 20.0, start = 1.0 }
"""
    (tmp_path / "c.toml").write_text(flight)
    code, out, err = cli("run", tmp_path / "c.toml", "-o", tmp_path / "s.h5", "-q", "-j", "1")
    assert code == 0, err + out
    with h5py.File(tmp_path / "s.h5") as f:
        g = f["simulation/speed_step"]
        assert g["completed"][()].all()
        h = g["history"]
        names = [s.decode() if isinstance(s, bytes) else str(s) for s in h["state"][()]]
        vt = h["x"][0, :, names.index("vt")]
        err = h["error"][0, :, 0]
    assert np.isfinite(vt).all()
    # the reference model's own response 20 s after the step, closed form: 20 (1 - e^(-20/5))
    want = 20.0 * (1.0 - np.exp(-20.0 / 5.0))
    assert vt[-1] - vt[0] == pytest.approx(want, abs=0.01 * 20.0)
    assert abs(err[-1]) < 0.01 * 20.0 and np.abs(err).max() > 0.05 * 20.0  # it tracks; the transient is real

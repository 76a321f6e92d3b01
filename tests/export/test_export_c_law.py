"""export-c: the discrete law ``<prefix>_<loop>_step()`` closes the loop in C exactly as the Python law does.

The same linear plant (the lateral loop's stored design plant at a node, discretized here with
``scipy.linalg.expm``; its constants printed with 17 digits into the C program) is flown 300
samples at 100 Hz by the C step function and by :meth:`ScheduledLaw.step` at a flight condition
between nodes, with position and rate limits that the commands hit (anti-windup active). Tolerance
1e-9 relative to the largest input: both sides form the same sums of the same table values in
nearly the same order; round-off differences (~1e-15 per step) grow only through the stable loop.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest
import scipy.linalg
from conftest import SMALL, build_schedule, c_array

from schedgen.export.c import export_c
from schedgen.schedule import open_schedule
from schedgen.schedule.controller import ScheduledLaw

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")


REFERENCES = {
    "first_order": None,
    "none": '{ type = "none" }',
    "second_order": '{ type = "second_order", natural_frequency = [2.0, 1.5], damping = [0.7, 0.9] }',
}


@pytest.mark.parametrize("reference", list(REFERENCES))
def test_c_step_matches_python(tmp_path, reference):
    text = SMALL
    if REFERENCES[reference]:
        text = text.replace('reference_model = { type = "first_order", time_constants = [0.5, 1.0] }',
                            f"reference_model = {REFERENCES[reference]}")
        assert REFERENCES[reference] in text
    path = build_schedule(tmp_path, text)
    sched = open_schedule(path)
    L = sched.loop("lateral")
    alt, spd, T, K = 10000.0, 450.0, 0.01, 300
    g = sched.lookup("lateral", altitude=alt, airspeed=spd)
    node = (0, 2)
    import h5py

    with h5py.File(path) as f:
        Ap, Bp, Cp, Dp = (f[f"design/lateral/{k}"][node] for k in ("A_p", "B_p", "C_p", "D_p"))
    n, m, p = Ap.shape[0], Bp.shape[1], Cp.shape[0]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = Ap * T, Bp * T
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n:]
    lim = {"aileron": (-2.0, 2.0), "rudder": (-2.5, 2.5)}
    rate = {"aileron": 10.0, "rudder": 15.0}
    r_cmd = np.array([0.6, 0.03])  # p_stab rad/s, beta rad: large enough to saturate
    # --- Python: the law on the plant, states (beta, p, r) plus constant vt, h for the schedule ---
    states = [*L.states, "vt", "h"]
    law = ScheduledLaw(sched, states, list(L.inputs), ["p_stab"], loops=["lateral"], input_limits=lim, rate_limits=rate)
    st = law.initial_state(1)
    dx = np.zeros(n)
    u_dev = np.zeros(m)
    us = []
    for _ in range(K):
        x = np.r_[g.x_trim + dx, spd, alt][None]
        yp = g.y_trim + Cp @ dx + Dp @ u_dev
        y = np.array([[yp[0]]])  # p_stab is an output; beta is read from the state
        out = law.step(st, x, y, {"lateral": r_cmd[None]}, T)
        u = out.u[0]
        us.append(u)
        u_dev = u - g.u_trim
        dx = Phi @ dx + Gam @ u_dev
    py = np.array(us)
    assert np.abs(py - g.u_trim).max() > 1.0 and (np.abs(py[:, 0]) >= 2.0 - 1e-12).any()  # limits were hit
    # --- C ---
    hdr = tmp_path / "gains.h"
    export_c(path, hdr)

    arr = c_array
    prog = f"""#include <stdio.h>
#include "gains.h"
int main(void)
{{
    static const double Phi[{n * n}] = {arr(Phi)}, Gam[{n * m}] = {arr(Gam)}, Cp[{p * n}] = {arr(Cp)}, Dp[{p * m}] = {arr(Dp)};
    static const double xt[{n}] = {arr(g.x_trim)}, ut[{m}] = {arr(g.u_trim)}, yt[{p}] = {arr(g.y_trim)}, r[{p}] = {arr(r_cmd)};
    double dx[{n}] = {{0}}, du[{m}] = {{0}}, xp[{n}], yp[{p}], u[{m}], nx[{n}];
    schedgen_lateral_state s;
    int k, i, j;
    schedgen_lateral_init(&s);
    s.u_min[0] = -2.0; s.u_max[0] = 2.0; s.u_min[1] = -2.5; s.u_max[1] = 2.5;
    s.rate_max[0] = 10.0; s.rate_max[1] = 15.0;
    for (k = 0; k < {K}; ++k) {{
        for (i = 0; i < {n}; ++i) xp[i] = xt[i] + dx[i];
        for (i = 0; i < {p}; ++i) {{
            double v = yt[i];
            for (j = 0; j < {n}; ++j) v += Cp[i * {n} + j] * dx[j];
            for (j = 0; j < {m}; ++j) v += Dp[i * {m} + j] * du[j];
            yp[i] = v;
        }}
        schedgen_lateral_step(&s, {alt!r}, {spd!r}, xp, yp, r, {T!r}, u);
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
    src = tmp_path / "law.c"
    src.write_text(prog)
    exe = tmp_path / "law"
    res = subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", str(exe), str(src), "-lm"],
                         cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    c_out = np.loadtxt(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines())
    assert c_out.shape == py.shape
    assert np.abs(c_out - py).max() <= 1e-9 * np.abs(py).max()

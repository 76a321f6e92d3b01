"""export-c: ``<prefix>_<loop>_step_adaptive()`` flies the adaptive augmentation in C as Python does.

The lateral loop's stored design plant at a node (discretized with scipy's expm, printed with 17
digits), with lost effectiveness Lambda = 0.3 I so that Theta really moves, is flown 300 samples at
100 Hz between grid nodes by the C step function and by :class:`ScheduledLaw` with
:class:`AdaptiveAugmentation`, in both modes, with the e-modification, a dead-zone and the
projection bound active. Tolerance 1e-9 of the largest input (the same sums of the same table
values in nearly the same order; round-off grows only through the stable loop).
"""

from __future__ import annotations

import shutil
import subprocess

import h5py
import numpy as np
import pytest
import scipy.linalg
from conftest import SMALL, build_schedule, c_array

from schedgen.export.c import export_c
from schedgen.schedule import open_schedule
from schedgen.schedule.adaptive_law import AdaptiveAugmentation
from schedgen.schedule.controller import ScheduledLaw

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")

ADAPTIVE = """
[design.adaptive]
mode = "{mode}"
nu = 0.1
gamma = {{ state = 2000.0, bias = 50.0, nonlinear = 500.0, feedforward = 2000.0 }}
lambda_min = 0.99
uncertainty_bound = 0.05
regressor = ["state", "bias", "abs(beta)*p", "feedforward"]
modification = "e"
sigma = 0.05
deadzone_e0 = 0.002
"""


@pytest.mark.parametrize("mode", ["mrac", "observer"])
def test_c_adaptive_step_matches_python(tmp_path, mode):
    text = SMALL.replace("input = [1.0, 1.0]\n", "input = [1.0, 1.0]\n" + ADAPTIVE.format(mode=mode))
    assert "[design.adaptive]" in text
    path = build_schedule(tmp_path, text)
    sched = open_schedule(path)
    L = sched.loop("lateral")
    alt, spd, T, K = 10000.0, 450.0, 0.01, 300
    g = sched.lookup("lateral", altitude=alt, airspeed=spd)
    with h5py.File(path) as f:
        Ap, Bp, Cp, Dp = (f[f"design/lateral/{k}"][0, 2] for k in ("A_p", "B_p", "C_p", "D_p"))
    n, m, p = Ap.shape[0], Bp.shape[1], Cp.shape[0]
    lam = np.array([0.3, 0.3])
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = Ap * T, (Bp * lam) * T
    E = scipy.linalg.expm(M)
    Phi, Gam = E[:n, :n], E[:n, n:]
    rate = {"aileron": 60.0, "rudder": 80.0}
    r_cmd = np.array([0.3, 0.01])
    states = [*L.states, "vt", "h"]
    aug = AdaptiveAugmentation(sched, record=True)
    law = ScheduledLaw(sched, states, list(L.inputs), ["p_stab"], loops=["lateral"], rate_limits=rate, augmentation=aug)
    st = law.initial_state(1)
    dx, u_dev, us = np.zeros(n), np.zeros(m), []
    for k in range(K):
        x = np.r_[g.x_trim + dx, spd, alt][None]
        yp = g.y_trim + Cp @ dx + Dp @ (lam * u_dev)
        out = law.step(st, x, np.array([[yp[0]]]), {"lateral": (r_cmd * (1.0 if (k // 100) % 2 == 0 else -1.0))[None]}, T)
        us.append(out.u[0])
        u_dev = out.u[0] - g.u_trim
        dx = Phi @ dx + Gam @ u_dev
    py = np.array(us)
    theta_py = aug.theta["lateral"][0]
    assert np.abs(theta_py).max() > 0.05  # the law adapted
    tmax = sched.lookup_adaptive("lateral", altitude=np.array([alt]), airspeed=np.array([spd])).theta_max[0]
    norms = np.linalg.norm(theta_py, axis=0)
    # inside the projection's boundary layer (f > 0: Proj acts), never beyond theta_max
    assert (norms > tmax / np.sqrt(1.1)).any() and (norms <= tmax * (1 + 1e-12)).all(), (norms, tmax)
    hdr = tmp_path / "gains.h"
    export_c(path, hdr)
    assert "schedgen_lateral_step_adaptive" in hdr.read_text()

    arr = c_array
    prog = f"""#include <stdio.h>
#include "gains.h"
int main(void)
{{
    static const double Phi[{n * n}] = {arr(Phi)}, Gam[{n * m}] = {arr(Gam)}, Cp[{p * n}] = {arr(Cp)}, Dp[{p * m}] = {arr(Dp)};
    static const double xt[{n}] = {arr(g.x_trim)}, ut[{m}] = {arr(g.u_trim)}, yt[{p}] = {arr(g.y_trim)}, r0[{p}] = {arr(r_cmd)};
    static const double lam[{m}] = {arr(lam)};
    double dx[{n}] = {{0}}, du[{m}] = {{0}}, xp[{n}], yp[{p}], u[{m}], nx[{n}], r[{p}];
    schedgen_lateral_state s;
    schedgen_lateral_adaptive a;
    int k, i, j;
    schedgen_lateral_init(&s);
    schedgen_lateral_adaptive_init(&a);
    for (i = 0; i < {m}; ++i) {{ s.u_min[i] = -HUGE_VAL; s.u_max[i] = HUGE_VAL; }}
    s.rate_max[0] = 60.0; s.rate_max[1] = 80.0;
    for (k = 0; k < {K}; ++k) {{
        for (i = 0; i < {p}; ++i) r[i] = r0[i] * (((k / 100) % 2 == 0) ? 1.0 : -1.0);
        for (i = 0; i < {n}; ++i) xp[i] = xt[i] + dx[i];
        for (i = 0; i < {p}; ++i) {{
            double v = yt[i];
            for (j = 0; j < {n}; ++j) v += Cp[i * {n} + j] * dx[j];
            for (j = 0; j < {m}; ++j) v += Dp[i * {m} + j] * lam[j] * du[j];
            yp[i] = v;
        }}
        schedgen_lateral_step_adaptive(&s, &a, {alt!r}, {spd!r}, xp, yp, r, {T!r}, u);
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
    for (i = 0; i < (int)(sizeof a.theta / sizeof a.theta[0]); ++i) printf("%.17g\\n", a.theta[i]);
    return 0;
}}
"""
    src = tmp_path / "law.c"
    src.write_text(prog)
    exe = tmp_path / "law"
    res = subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", str(exe), str(src), "-lm"],
                         cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[:3000]
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    c_u = np.loadtxt(lines[:K])
    c_theta = np.array([float(v) for v in lines[K:]]).reshape(theta_py.shape)
    assert np.abs(c_u - py).max() <= 1e-9 * np.abs(py).max(), np.abs(c_u - py).max()
    assert np.abs(c_theta - theta_py).max() <= 1e-9 * np.abs(theta_py).max()

"""AD linearization against central finite differences of the model (an independent computation)."""

import numpy as np
import pytest

from schedgen.config import Condition
from schedgen.envelope.linearize import linearize
from schedgen.envelope.trim import trim_grid
from schedgen.models import load


def central_differences(fn, x0, n_out, step):
    jac = np.empty((n_out, len(x0)))
    for j in range(len(x0)):
        h = step * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        jac[:, j] = (fn(xp) - fn(xm)) / (2 * h)
    return jac


@pytest.mark.parametrize("name, alt, speed", [("f16", 10000.0, 500.0), ("f16", 0.0, 300.0), ("aerosonde", 500.0, 25.0)])
def test_ad_matches_finite_differences(name, alt, speed):
    model = load(name)
    r = trim_grid(model, np.array([alt]), np.array([speed]), Condition())
    assert r.feasible[0] == 1
    x, u = r.x[0], r.u[0]
    lin = linearize(model, r.x, r.u)
    step = 1e-6
    A = central_differences(lambda xx: model.evaluate(xx, u), x, model.nx, step)
    B = central_differences(lambda uu: model.evaluate(x, uu), u, model.nx, step)
    C = central_differences(lambda xx: model.evaluate_outputs(xx, u), x, model.ny, step)
    D = central_differences(lambda uu: model.evaluate_outputs(x, uu), u, model.ny, step)
    # Central differences with a 1e-6 relative step are accurate to ~1e-8 relative on smooth
    # functions; a piecewise-linear table kink inside the step would show as an O(1) error.
    for ad, fd in ((lin.A[0], A), (lin.B[0], B), (lin.C[0], C), (lin.D[0], D)):
        np.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_nan_rows_give_nan_matrices():
    model = load("f16")
    x = np.full((2, model.nx), np.nan)
    u = np.full((2, model.nu), np.nan)
    lin = linearize(model, x, u)
    assert np.isnan(lin.A).all() and np.isnan(lin.D).all()

"""The margins' compiled kernel (schedgen/analysis/margins/kernel.c) against the numpy code.

The kernel transcribes the numpy searches point by point; the numpy path (``kernel.LIB = None``)
is the oracle, and the return-difference path (``MODAL = False``, no modal form, no kernel) an
independent one. On random stable LQR PI loops (lateral 3-state / 2-input with first- and
second-order actuators, pitch 2-state / 1-input, disk skews 1 and 0.5) every margin agrees with
the numpy path within 1e-9 relative (measured 7e-13 here and 3e-11 on the F-16 40 x 40 grid:
the two differ by rounding, amplified through the crossing and peak refinements) and with the
return-difference path within 1e-8 (the bound tests/analysis/test_margin_paths.py sets between
the two numpy paths). The mu bounds agree with numpy's within 1e-12 (Osborne; measured 4e-16)
and 1e-9 (the Newton polish, whose stopping test can fall one step apart; measured 4e-11), and
respect rho(M) <= polished <= Osborne (the structured
singular value's lower bound; the polish never goes above its start). Results do not depend on
how the points are batched.

The suite runs with ``SCHEDGEN_COMPILE=0`` (tests/conftest.py); here the kernel is compiled once
into a temporary cache.
"""

import numpy as np
import pytest
from random_loops import loops

from schedgen import native
from schedgen.analysis.margins import Dynamics, MarginsSpec, compute_margins, kernel
from schedgen.analysis.margins import compute as margins_compute
from schedgen.analysis.margins import mu as mu_mod
from schedgen.analysis.margins.results import FIELDS


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    if native.compiler() is None:
        pytest.skip("no C compiler")
    path = tmp_path_factory.mktemp("kernel") / "kernel.so"
    assert kernel.build(path) == 0
    return kernel._bind(__import__("ctypes").CDLL(str(path)))


_SPEC = {"actuators": {"aileron": Dynamics("second_order", natural_frequency=40.0, damping=0.5),
                       "rudder": Dynamics("first_order", time_constant=0.05),
                       "elevator": Dynamics("first_order", time_constant=0.0495)}}
_CASES = [("lat", ["aileron", "rudder"], ["beta", "p", "r"]), ("lon", ["elevator"], ["alpha", "q"])]


def _run(arrs, names, spec):
    return compute_margins(*arrs, *names, spec)


def _assert_close(a, b, rtol, what):
    for field in (*FIELDS, "stable"):
        x, y = np.asarray(getattr(a, field), float), np.asarray(getattr(b, field), float)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=f"{what} {field}")
        fin = np.isfinite(y)
        np.testing.assert_array_equal(x[~fin], y[~fin], err_msg=f"{what} {field}")
        np.testing.assert_allclose(x[fin], y[fin], rtol=rtol, atol=1e-12, err_msg=f"{what} {field}")


@pytest.mark.parametrize("skew", [1.0, 0.5])
def test_kernel_margins_match_numpy_and_return_difference(lib, skew, monkeypatch):
    spec = MarginsSpec(disk_skew=skew, **_SPEC)
    for (label, inputs, states), arrs in zip(_CASES, loops(24, seed=5)):
        names = (inputs, states)
        monkeypatch.setattr(kernel, "LIB", lib)
        fast = _run(arrs, names, spec)
        assert fast.stable.all(), label
        monkeypatch.setattr(kernel, "LIB", None)
        ref = _run(arrs, names, spec)
        monkeypatch.setattr(margins_compute, "MODAL", False)
        slow = _run(arrs, names, spec)
        monkeypatch.setattr(margins_compute, "MODAL", True)
        _assert_close(fast, ref, 1e-9, f"{label} kernel vs numpy")
        _assert_close(fast, slow, 1e-8, f"{label} kernel vs return difference")


def test_kernel_results_do_not_depend_on_batching(lib, monkeypatch):
    monkeypatch.setattr(kernel, "LIB", lib)
    spec = MarginsSpec(**_SPEC)
    (_, inputs, states), arrs = _CASES[0], loops(12, seed=9)[0]
    whole = _run(arrs, (inputs, states), spec)
    parts = [_run([a[sl] for a in arrs], (inputs, states), spec) for sl in (slice(0, 5), slice(5, 12))]
    for field in (*FIELDS, "stable"):
        joined = np.concatenate([getattr(p, field) for p in parts])
        np.testing.assert_array_equal(getattr(whole, field), joined, err_msg=field)


def test_kernel_mu_bounds_match_numpy(lib, monkeypatch):
    rng = np.random.default_rng(2)
    M = rng.normal(size=(2000, 3, 3)) + 1j * rng.normal(size=(2000, 3, 3))
    M[:200] *= np.logspace(-6, 6, 200)[:, None, None]  # widely scaled
    M[200:400, 0, :] *= 30.0  # badly balanced rows
    Q = np.linalg.qr(M[400:420])[0]
    M[400:420] = Q * rng.uniform(0.5, 2.0, (20, 1, 1))  # all singular values equal: the kernel
    M[420] = np.eye(3)  # leaves these to numpy (an ill-defined top pair), where LAPACK decides
    assert kernel.mu3_polish(lib, M[400:421], 60, None, 1e-12, None, True)[2].all()
    monkeypatch.setattr(kernel, "LIB", None)
    up_np = mu_mod.mu_upper(M)
    pol_np, x_np = mu_mod.mu_polish(M, return_x=True)
    x0 = x_np + 0.2 * rng.normal(size=x_np.shape)
    warm_np = mu_mod.mu_polish(M, iters=5, x0=x0, restart=False)
    monkeypatch.setattr(kernel, "LIB", lib)
    up = mu_mod.mu_upper(M)
    pol = mu_mod.mu_polish(M)
    warm = mu_mod.mu_polish(M, iters=5, x0=x0, restart=False)
    np.testing.assert_allclose(up, up_np, rtol=1e-12)
    np.testing.assert_allclose(pol, pol_np, rtol=1e-9)
    np.testing.assert_allclose(warm, warm_np, rtol=1e-9)
    rho = np.abs(np.linalg.eigvals(M)).max(axis=1)
    assert (pol >= rho * (1 - 1e-12)).all() and (pol <= up * (1 + 1e-15)).all()
    # with a threshold: polished as far as without one, or stopped under the threshold
    below = pol * rng.uniform(0.9, 1.1, pol.size)
    capped = mu_mod.mu_polish(M, below=below)
    assert ((capped < below) | np.isclose(capped, pol, rtol=1e-9)).all()


def test_kernel_library_is_not_used_when_disabled_or_missing(tmp_path, monkeypatch):
    monkeypatch.setenv("SCHEDGEN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("SCHEDGEN_COMPILE", "0")
    assert kernel.load() is None and not list(tmp_path.iterdir())  # nothing built either
    monkeypatch.setenv("SCHEDGEN_COMPILE", "1")
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    assert kernel.load() is None and kernel.build() == 1
    monkeypatch.delenv("CC")
    if native.compiler() is None:
        pytest.skip("no C compiler")
    assert kernel.load(build_missing=False) is None  # not built yet, no compile started
    assert not kernel.library_path().with_suffix(".lock").exists()
    # the first load that misses it compiles it (every run of the machine then takes one path)
    assert kernel.load() is not None and kernel.library_path().is_file()
    assert not kernel.library_path().with_suffix(".lock").exists()

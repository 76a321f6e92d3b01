"""The trim's compiled kernel (schedgen/envelope/trim_kernel.c) against the numpy solves.

The kernel runs trim.py's Newton and bounded least-squares iterations point by point, calling the
model's compiled CasADi functions; the numpy path (``native = None``) is the oracle for what the
trim decides, and the model itself (CasADi's virtual machine, ``model.evaluate``) an independent
one for what a trim is. Both converge to ``tolerance`` and differ only by the rounding of their
linear solves (the kernel's LU against LAPACK's), so on every grid here, and on the F-16 and
Aerosonde 40 x 40 grids of the report (bench/_configs.py), the feasible masks, methods and
reasons are identical and the trims agree within 1e-9 relative (measured: 1.7e-13 F-16, 4e-16
Aerosonde; the tolerance leaves room for another compiler's rounding of the model code). Residuals
of points without a trim agree within 1e-5 relative (measured 1e-13 F-16; 6e-7 at one Aerosonde
point outside its data range, where the least-squares minimum is flat): their reasons print two
digits. The kernel's linear solve matches numpy.linalg.solve, and numpy.linalg.lstsq (the
fallback of trim.py's _solve) on exactly singular matrices. Results do not depend on the batch.

The suite runs with ``SCHEDGEN_COMPILE=0`` (tests/conftest.py); here the kernel and the models'
trim functions are compiled once into a temporary cache.
"""

import ctypes

import casadi as ca
import numpy as np
import pytest

from schedgen import native
from schedgen.config import Condition, TrimOptions
from schedgen.envelope import compiled, trim, trim_kernel
from schedgen.models import load

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler")

TOL = TrimOptions().tolerance


@pytest.fixture(scope="module")
def kernel_functions(tmp_path_factory):
    """model name -> (model, trim._Functions with the kernel), compiled into a temporary cache."""
    cache = tmp_path_factory.mktemp("trim-kernel")
    lib_path = cache / "trim_kernel.so"
    assert trim_kernel.build(lib_path) == 0
    lib = trim_kernel._bind(ctypes.CDLL(str(lib_path)))
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SCHEDGEN_CACHE_DIR", str(cache))
        mp.setenv("SCHEDGEN_COMPILE", "1")
        mp.setattr(trim_kernel, "LIB", lib)
        for name, params in (("f16", {"xcg": 0.35}), ("aerosonde", {})):
            model = load(name, **params)
            for fn_name, parts, build in trim._recipes(model):
                assert compiled.cache_now(fn_name, parts, build) == 0
            F = trim._Functions(model)
            assert F.native is not None
            out[name] = (model, F)
    return out, lib


def _both(model, F, monkeypatch, alts, speeds, condition, options=None):
    monkeypatch.setitem(trim._CACHE, id(model), (model, F))
    nat = F.native
    fast = trim.trim_grid(model, alts, speeds, condition, options)
    monkeypatch.setattr(F, "native", None)
    ref = trim.trim_grid(model, alts, speeds, condition, options)
    monkeypatch.setattr(F, "native", nat)
    return fast, ref


CASES = [
    ("f16", np.linspace(0.0, 40000.0, 12), np.linspace(150.0, 900.0, 12), Condition(), None),
    ("f16", np.linspace(0.0, 40000.0, 10), np.linspace(150.0, 900.0, 10), Condition(turn_rate=0.2), None),  # continuation
    ("f16", np.linspace(0.0, 40000.0, 10), np.linspace(150.0, 900.0, 10), Condition(), TrimOptions(max_iterations=4)),
    ("aerosonde", np.linspace(0.0, 6000.0, 10), np.linspace(8.0, 45.0, 10), Condition(turn_rate=0.5), None),
]


@pytest.mark.parametrize("name, alts, speeds, condition, options", CASES)
def test_kernel_trims_match_numpy_and_the_model(kernel_functions, monkeypatch, name, alts, speeds, condition, options):
    model, F = kernel_functions[0][name]
    fast, ref = _both(model, F, monkeypatch, alts, speeds, condition, options)
    np.testing.assert_array_equal(fast.feasible, ref.feasible)
    assert fast.method == ref.method
    assert fast.reason == ref.reason
    ok = fast.feasible == 1
    assert ok.sum() > 10 and (~ok).sum() > 3  # both kinds of point are compared
    for field in ("x", "u", "y"):
        a, b = getattr(fast, field), getattr(ref, field)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=field)
        np.testing.assert_allclose(a[ok], b[ok], rtol=1e-9, atol=1e-12 * np.abs(b[ok]).max(), err_msg=field)
    np.testing.assert_array_equal(np.isnan(fast.residual), np.isnan(ref.residual))
    big = np.isfinite(ref.residual) & (ref.residual >= TOL)
    np.testing.assert_array_equal(fast.residual >= TOL, ref.residual >= TOL)
    np.testing.assert_allclose(fast.residual[big], ref.residual[big], rtol=1e-5)
    # the model at the kernel's trims: an equilibrium (its residual states' derivatives vanish)
    idx = [model.states.index(n) for n in model.trim.residuals]
    for k in np.flatnonzero(ok):
        assert np.abs(model.evaluate(fast.x[k], fast.u[k])[idx]).max() < TOL, k


def test_kernel_results_do_not_depend_on_the_batch(kernel_functions):
    model, F = kernel_functions[0]["f16"]
    c = trim.condition_matrix(np.linspace(0.0, 40000.0, 8), np.linspace(150.0, 900.0, 8), Condition())
    lo, hi = trim._search_box(model)
    z0 = np.tile(model.trim.guess, (len(c), 1))
    z, res, ok = F.native.newton(z0, c, lo, hi, TOL, 40)
    assert ok.any() and not ok.all()
    perm = np.random.default_rng(0).permutation(len(c))
    zp, rp, okp = F.native.newton(z0[perm], c[perm], lo, hi, TOL, 40)
    np.testing.assert_array_equal(zp, z[perm])
    np.testing.assert_array_equal(rp, res[perm])
    np.testing.assert_array_equal(okp, ok[perm])
    blo, bhi = trim._real_box(model)
    zb, rb = F.native.bounded_lsq(z, c, blo, bhi, TOL, 60)
    parts = [F.native.bounded_lsq(z[s], c[s], blo, bhi, TOL, 60) for s in (slice(0, 1), slice(1, 30), slice(30, None))]
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), zb)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), rb)


def test_kernel_solve_matches_numpy(kernel_functions):
    lib = kernel_functions[1]
    rng = np.random.default_rng(3)
    for n in (1, 2, 6, 16):
        for _ in range(20):
            A = rng.normal(size=(n, n)) * np.logspace(-3, 3, n)[rng.permutation(n)]  # badly scaled rows
            b = rng.normal(size=n)
            x = trim_kernel.solve(lib, A, b)
            ref = np.linalg.solve(A, b)
            # both backward stable: the difference is bounded by cond(A) times rounding
            assert np.abs(x - ref).max() <= 1e-13 * np.linalg.cond(A) * np.abs(ref).max()
    # exactly singular (a zero pivot): numpy raises and trim._solve takes lstsq's minimum norm
    # solution; so does the kernel
    for n, rank in ((2, 1), (6, 4), (6, 5), (6, 0)):
        U, V = rng.normal(size=(n, rank)), rng.normal(size=(rank, n))
        A = U @ V
        A[:, -1] = 0.0  # an exactly zero column: LU meets an exactly zero pivot
        b = rng.normal(size=n)
        with pytest.raises(np.linalg.LinAlgError):
            np.linalg.solve(A, b)
        ref = np.linalg.lstsq(A, b, rcond=None)[0]
        np.testing.assert_allclose(trim_kernel.solve(lib, A, b), ref, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(ref).max()))
    with pytest.raises(ValueError, match="n x n"):
        trim_kernel.solve(lib, np.eye(17), np.ones(17))


def test_kernel_is_not_used_when_disabled_or_missing(tmp_path, monkeypatch, kernel_functions):
    monkeypatch.setenv("SCHEDGEN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("SCHEDGEN_COMPILE", "0")
    assert trim_kernel.load() is None and not list(tmp_path.iterdir())  # nothing built either
    monkeypatch.setenv("SCHEDGEN_COMPILE", "1")
    assert trim_kernel.load(build_missing=False) is None  # not built yet, no compile started
    assert not trim_kernel.library_path().with_suffix(".lock").exists()
    # a formulation too large for the kernel
    big = ca.SX.sym("z", trim_kernel.NZ_MAX + 1)
    fn = ca.Function("f", [big, ca.SX.sym("c", 5)], [big, ca.jacobian(big, big)])
    assert not trim_kernel.Native.supports(fn, fn)


def test_kernel_on_the_vm_gives_the_compiled_bits(kernel_functions, monkeypatch):
    """Before a model's code is compiled the kernel calls its functions on CasADi's virtual
    machine (a callback in the C calling convention): the same trims, bit for bit, as with the
    compiled libraries, so a model's first run and its later runs agree exactly."""
    for name, (model, F) in kernel_functions[0].items():
        fe = trim.residual_function(model)
        fr = trim.residual_only_function(fe)
        vm = trim_kernel.bind(fe, None, fr, None, lib=kernel_functions[1])
        assert vm is not None and not isinstance(vm._keep[0], ctypes.CDLL)  # a callback, no library
        c = trim.condition_matrix(np.linspace(0.0, 40000.0 if name == "f16" else 6000.0, 6),
                                  np.linspace(150.0, 900.0, 6) if name == "f16" else np.linspace(8.0, 45.0, 6), Condition())
        lo, hi = trim._search_box(model)
        z0 = np.tile(model.trim.guess, (len(c), 1))
        for a, b in zip(vm.newton(z0, c, lo, hi, TOL, 40), F.native.newton(z0, c, lo, hi, TOL, 40)):
            np.testing.assert_array_equal(a, b)
        blo, bhi = trim._real_box(model)
        for a, b in zip(vm.bounded_lsq(z0, c, blo, bhi, TOL, 60), F.native.bounded_lsq(z0, c, blo, bhi, TOL, 60)):
            np.testing.assert_array_equal(a, b)

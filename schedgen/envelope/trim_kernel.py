"""The trim's compiled kernel (``trim_kernel.c``, loaded with ctypes): the per-point loops of
:mod:`~schedgen.envelope.trim`'s Newton and bounded least-squares solves in C.

Batched numpy spends most of those solves in per-call overhead: every Newton iteration or
damping step is a dozen small array operations, gathers and scatters on the rows still active,
around a CasADi evaluation of a few microseconds per row. ``trim_kernel.c`` runs the same
iterations one point at a time and calls the model's CasADi-generated C functions directly
(``trim_residual`` and ``trim_r``, from the libraries :mod:`schedgen.envelope.compiled` caches),
with the same clipping, acceptance and stopping tests; it evaluates a backtracking or damping
ladder in order up to the step numpy would take, where numpy evaluates the whole ladder at once.
The linear solves are its own LU with partial pivoting (numpy's are LAPACK's), so trims differ
from the numpy path's by rounding only: the numpy code stays the reference, the fallback and the
tests' oracle (tests/envelope/test_trim_kernel.py).

The library is built and cached like the margins kernel (:mod:`schedgen.analysis.margins.kernel`,
:mod:`schedgen.native`): named by the SHA-256 of the C source, the compiler flags and the
platform, compiled by the first import that misses it (about half a second, once per machine).
The kernel calls a model's trim functions through the CasADi C calling convention: the entry
points of their compiled libraries when cached, otherwise a callback that evaluates the same
function on CasADi's virtual machine (slower per call; the numbers are the same bits as the
compiled code's). So a model's first run, while its code compiles in the background, and its
later runs give the same trims, as do chunks, workers and resumed chunks. numpy solves only where
the kernel is not used: ``SCHEDGEN_COMPILE=0``, no C compiler, a formulation the kernel does not
take (:meth:`Native.supports`); its trims agree with the kernel's to rounding.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np

from schedgen.native import FLAGS, compile_into, kernel_library, load_kernel

__all__ = ["LIB", "NZ_MAX", "SOURCE", "Native", "bind", "build", "library_path", "load", "solve"]

#: The C source of the kernel.
SOURCE = Path(__file__).with_name("trim_kernel.c")
#: Free variables (and residuals) at most; larger formulations stay in numpy (``NZ_MAX`` in C).
NZ_MAX = 16

_dbl = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
_u8 = np.ctypeslib.ndpointer(np.uint8, flags="C_CONTIGUOUS")
_i64 = np.ctypeslib.ndpointer(np.int64, flags="C_CONTIGUOUS")
#: ``int NAME(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)``
_CASADI_FN = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_void_p),
                              ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int)


class _Fns(ctypes.Structure):
    """``TrimFns`` of trim_kernel.c."""

    _fields_ = [("eval", ctypes.c_void_p), ("resid", ctypes.c_void_p), ("nz", ctypes.c_int64), ("nr", ctypes.c_int64),
                ("jnnz", ctypes.c_int64), ("jlin", ctypes.c_void_p), ("sz_arg", ctypes.c_int64),
                ("sz_res", ctypes.c_int64), ("sz_iw", ctypes.c_int64), ("sz_w", ctypes.c_int64)]


def library_path() -> Path:
    """Where the compiled kernel is cached (named by the digest of source, flags and platform)."""
    return kernel_library("trim_kernel", SOURCE, FLAGS)


def _bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    L, D, P = ctypes.c_int64, ctypes.c_double, ctypes.POINTER(_Fns)
    lib.trim_newton.argtypes = [P, L, _dbl, _dbl, L, _dbl, _dbl, D, L, _dbl, _u8, _i64]
    lib.trim_newton.restype = L
    lib.trim_lsq.argtypes = [P, L, _dbl, _dbl, L, _dbl, _dbl, D, L, _dbl, _i64]
    lib.trim_lsq.restype = L
    lib.trim_solve.argtypes = [L, _dbl, _dbl, _dbl]
    lib.trim_solve.restype = L
    return lib


def load(build_missing: bool = True) -> ctypes.CDLL | None:
    """The kernel library (:func:`schedgen.native.load_kernel`): compiled first, in this process
    (about half a second, once per machine and kernel source), when missing and
    ``build_missing``; None without it (the trim then solves with numpy)."""
    return load_kernel(SOURCE, library_path(), FLAGS, _bind, build_missing)


def build(lib: Path | None = None) -> int:
    """Compile the kernel into ``lib`` (default :func:`library_path`) in this process, atomically;
    returns 0 on success."""
    return compile_into(SOURCE, library_path() if lib is None else lib, FLAGS)


def solve(lib: ctypes.CDLL, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The kernel's linear solve of ``A x = b`` (``A`` n x n; the minimum-norm least-squares
    solution when ``A`` is exactly singular), for tests."""
    A, b = np.ascontiguousarray(A, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
    x = np.empty(len(b))
    if lib.trim_solve(len(b), A, b, x):
        raise ValueError(f"solve: A must be n x n with 1 <= n <= {NZ_MAX}, got {A.shape}")
    return x


class Native:
    """A model's trim functions handed to the kernel: the entry points of their compiled
    libraries, their sizes and the Jacobian's sparsity.

    Parameters
    ----------
    lib : ctypes.CDLL
        The kernel (:data:`LIB`).
    evaluate, residual : tuple of (casadi.Function, pathlib.Path)
        ``trim_residual`` ((z, c) -> (r, J)) and ``trim_r`` ((z, c) -> r), each loaded from the
        compiled library at the path.

    Attributes
    ----------
    stats : numpy.ndarray
        Evaluations of ``trim_residual`` and ``trim_r`` the kernel has made (a count, for
        measurements).
    """

    def __init__(self, lib: ctypes.CDLL, evaluate: tuple[Any, Path | None], residual: tuple[Any, Path | None]) -> None:
        (fe, pe), (fr, pr) = evaluate, residual
        self.lib = lib
        self._keep: list[Any] = []  # the libraries or callbacks the entry points live in
        entry = [self._entry(fn, path) for fn, path in ((fe, pe), (fr, pr))]
        self.nz, self.nr, self.nc = fe.size1_in(0), fe.size1_out(0), fe.size1_in(1)
        sp = fe.sparsity_out(1)
        rows, cols = sp.get_triplet()  # in the order of the nonzeros
        self._jlin = np.asarray(rows, np.int64) * self.nz + np.asarray(cols, np.int64)
        sizes = [max(f.sz_arg(), 2) for f in (fe, fr)], [max(f.sz_res(), 2) for f in (fe, fr)]
        self._fns = _Fns(entry[0], entry[1], self.nz, self.nr, self._jlin.size, self._jlin.ctypes.data,
                         max(sizes[0]), max(sizes[1]), max(fe.sz_iw(), fr.sz_iw()), max(fe.sz_w(), fr.sz_w()))
        self._ref = ctypes.byref(self._fns)
        self.stats = np.zeros(2, np.int64)

    def _entry(self, fn: Any, path: Path | None) -> int:
        """The address of ``fn`` in the CasADi C calling convention: its compiled library's entry
        point (``path``), or a callback evaluating it on CasADi's virtual machine."""
        if path is not None:
            dll = ctypes.CDLL(str(path))
            self._keep.append(dll)
            return ctypes.cast(getattr(dll, fn.name()), ctypes.c_void_p).value
        buf, run = fn.buffer()
        ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(ins):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(outs):
            buf.set_res(i, memoryview(a))
        plan = [(a.ctypes.data, 8 * a.size) for a in ins], [(a.ctypes.data, 8 * a.size) for a in outs]

        def call(arg: Any, res: Any, iw: Any, w: Any, mem: int) -> int:
            try:
                for i, (addr, nbytes) in enumerate(plan[0]):
                    if arg[i]:
                        ctypes.memmove(addr, arg[i], nbytes)
                    else:  # CasADi's convention: a null argument is zeros
                        ctypes.memset(addr, 0, nbytes)
                run()
                for i, (addr, nbytes) in enumerate(plan[1]):
                    if res[i]:
                        ctypes.memmove(res[i], addr, nbytes)
                return 0
            except BaseException:  # noqa: BLE001 - the kernel reports the failure; numpy solves
                return 1

        cb = _CASADI_FN(call)
        self._keep += [cb, buf, run, ins, outs]
        return ctypes.cast(cb, ctypes.c_void_p).value

    @staticmethod
    def supports(evaluate: Any, residual: Any) -> bool:
        """Whether the kernel takes these trim functions (their sizes and shapes)."""
        nz, nr = evaluate.size1_in(0), evaluate.size1_out(0)
        return (0 < nz <= NZ_MAX and 0 < nr <= NZ_MAX and evaluate.size2_in(0) == 1 and evaluate.size2_in(1) == 1
                and evaluate.size_out(1) == (nr, nz) and residual.size_out(0) == (nr, 1)
                and evaluate.sparsity_in(0).is_dense() and evaluate.sparsity_in(1).is_dense()
                and evaluate.sparsity_out(0).is_dense() and residual.sparsity_out(0).is_dense())

    def _args(self, z0: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
        z = np.array(z0, dtype=np.float64, order="C")  # a copy: the kernel iterates in it
        return (z, np.ascontiguousarray(c, dtype=np.float64), np.ascontiguousarray(lo, dtype=np.float64),
                np.ascontiguousarray(hi, dtype=np.float64))

    def newton(self, z0: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float,
               max_iter: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """trim.py's ``_newton`` by the kernel: ``z``, ``max|r|`` and the converged mask, or None
        (a square residual only; a CasADi function failing: the caller uses numpy)."""
        if self.nr != self.nz:
            return None
        z, c, lo, hi = self._args(z0, c, lo, hi)
        n = len(z)
        res, ok = np.empty(n), np.empty(n, np.uint8)
        if self.lib.trim_newton(self._ref, n, z, c, c.shape[1], lo, hi, float(tol), int(max_iter), res, ok, self.stats):
            return None
        return z, res, ok.view(bool)

    def bounded_lsq(self, z0: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float,
                    max_iter: int) -> tuple[np.ndarray, np.ndarray] | None:
        """trim.py's ``_bounded_lsq`` by the kernel: ``z`` and ``max|r|``, or None (as :meth:`newton`)."""
        z, c, lo, hi = self._args(z0, c, lo, hi)
        res = np.empty(len(z))
        if self.lib.trim_lsq(self._ref, len(z), z, c, c.shape[1], lo, hi, float(tol), int(max_iter), res, self.stats):
            return None
        return z, res


def bind(evaluate: Any, evaluate_lib: Path, residual: Any, residual_lib: Path,
         lib: ctypes.CDLL | None = None) -> Native | None:
    """The kernel for a model's trim functions, or None (numpy solves).

    Parameters
    ----------
    evaluate, residual : casadi.Function
        ``trim_residual`` and ``trim_r`` as :func:`schedgen.envelope.compiled.cached` returned
        them: compiled code loaded from ``evaluate_lib`` and ``residual_lib``, or functions on
        CasADi's virtual machine (called back, module docstring).
    evaluate_lib, residual_lib : pathlib.Path
    lib : ctypes.CDLL, optional
        The kernel (default :data:`LIB`).

    Returns
    -------
    Native or None
        None without the kernel or for a formulation the kernel does not take
        (:meth:`Native.supports`).
    """
    lib = LIB if lib is None else lib
    if lib is None or not Native.supports(evaluate, residual):
        return None
    paths = [p if f.class_name() == "External" else None for f, p in ((evaluate, evaluate_lib), (residual, residual_lib))]
    try:
        return Native(lib, (evaluate, paths[0]), (residual, paths[1]))
    except (OSError, AttributeError):  # the library went (pruned) or lacks the entry point
        return None


#: The kernel for this process (None: numpy). Settled at import (module docstring).
LIB: ctypes.CDLL | None = load()

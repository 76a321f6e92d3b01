"""The margins' compiled kernel (``kernel.c``, loaded with ctypes): the per-point work of
:mod:`~schedgen.analysis.margins.compute` in C.

Batched numpy spends most of the margins' searches in per-call overhead: each step of a root,
peak or D-scaling search is dozens of small array operations on the few brackets still active.
``kernel.c`` runs the same steps one point or bracket at a time: the coarse sweep on the modal
form (sensitivity diagonals, crossing functions, Osborne bounds), the scans of the coarse samples
for brackets, near misses and peaks, :func:`~schedgen.analysis.margins.frequency.peak_refine` and
:func:`~schedgen.analysis.margins.frequency.illinois` on the exact response, compute.py's
``polish_peak``, and :func:`~schedgen.analysis.margins.mu.mu_upper` /
:func:`~schedgen.analysis.margins.mu.mu_polish` for 3 x 3 matrices. The arithmetic is the numpy
code's, rearranged only where the result is the same to rounding (a square root for
``exp(log(r) / 2)``, ``conj(d) / |d|^2`` for ``1 / d``); the numpy code stays the reference, the
fallback, and the tests' oracle (tests/analysis/test_margin_kernel.py: margins within 1e-9).

The library is built and cached like :mod:`schedgen.envelope.compiled`'s (:mod:`schedgen.native`):
in its cache directory, named by the SHA-256 of the C source, the compiler flags and the
platform. The first import that misses it compiles it (in about half a second, once per machine
and kernel source; other processes wait for that compile), so a machine's first run takes the
path its later runs take and their results are the same bits. Runs without a C compiler or with
``SCHEDGEN_COMPILE=0`` use numpy (margins equal to rounding). Whether the kernel is used is
settled once, when this module is imported, so forked pipeline workers all take the same path as
their parent.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import numpy as np

from schedgen.native import compile_into, kernel_library, load_kernel

__all__ = ["FLAGS", "LIB", "NZ_MAX", "SOURCE", "Modal", "build", "library_path", "load", "local_max", "mu3_polish", "mu3_upper", "near_misses", "peak_select", "sign_changes"]

#: The C source of the kernel.
SOURCE = Path(__file__).with_name("kernel.c")
#: :data:`schedgen.native.FLAGS` at ``-O3`` (auto-vectorization: no reassociation, no contraction,
#: so the same results as ``-O2``; 11 % faster on the coarse sweep).
FLAGS = ("-O3", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")

_dbl = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
_u8 = np.ctypeslib.ndpointer(np.uint8, flags="C_CONTIGUOUS")
_dbl_or_null = ctypes.c_void_p


def library_path() -> Path:
    """Where the compiled kernel is cached (named by the digest of source, flags and platform)."""
    return kernel_library("margins_kernel", SOURCE, FLAGS)


class _ModalStruct(ctypes.Structure):
    _fields_ = [("nz", ctypes.c_int64), ("m", ctypes.c_int64), ("n", ctypes.c_int64), ("lam", ctypes.c_void_p),
                ("CV0", ctypes.c_void_p), ("CV1", ctypes.c_void_p), ("VB0", ctypes.c_void_p), ("VB1", ctypes.c_void_p),
                ("cs", ctypes.c_double)]


_i64 = np.ctypeslib.ndpointer(np.int64, flags="C_CONTIGUOUS")
_md = ctypes.POINTER(_ModalStruct)


def _bind(lib: ctypes.CDLL) -> ctypes.CDLL:
    L, I, D = ctypes.c_int64, ctypes.c_int, ctypes.c_double
    parts: list[Any] = [_dbl, _dbl, _u8, _dbl] * 2  # per break point: fg, fp, neg, disk
    lib.m_coarse.argtypes = [_md, L, _i64, L, _dbl, _dbl, _dbl, _dbl, _dbl, *parts]
    lib.m_peak.argtypes = [_md, L, _i64, _i64, _i64, _i64, _dbl_or_null, _dbl, _dbl, I, D]
    lib.m_illinois.argtypes = [_md, L, _i64, _i64, _i64, _i64, _dbl, _dbl, _dbl, _dbl, I]
    lib.m_polish_peak.argtypes = [_md, L, I, _i64, _dbl, _dbl, I, _dbl, _dbl, _u8]
    for f in (lib.m_coarse, lib.m_peak, lib.m_illinois, lib.m_polish_peak):
        f.restype = None
    lib.m_local_max.argtypes = [L, L, L, _dbl, D, D, _dbl_or_null, _dbl_or_null, _i64, _i64, _i64, _i64, _i64]
    lib.m_local_max.restype = L
    lib.m_near_misses.argtypes = [L, L, L, _dbl, D, _dbl_or_null, _i64, _i64, *[_i64] * 6, _i64]
    lib.m_near_misses.restype = L
    lib.m_sign_changes.argtypes = [L, L, L, _dbl, _dbl_or_null, _i64, _i64, _i64]
    lib.m_sign_changes.restype = L
    lib.m_peak_select.argtypes = [L, L, L, _dbl, _i64, _i64, D, L, _i64, _i64, _i64, _i64]
    lib.m_peak_select.restype = L
    lib.mu3_upper.argtypes = [ctypes.c_int64, _dbl, _dbl]
    lib.mu3_upper.restype = None
    lib.mu3_polish.argtypes = [ctypes.c_int64, _dbl, _dbl_or_null, ctypes.c_int, ctypes.c_double, _dbl_or_null,
                               ctypes.c_int, _dbl, _dbl, _u8]
    lib.mu3_polish.restype = None
    return lib


def load(build_missing: bool = True) -> ctypes.CDLL | None:
    """The kernel library (:func:`schedgen.native.load_kernel`): compiled first, in this process
    (about half a second, once per machine and kernel source), when missing and
    ``build_missing``; None without it (callers then use numpy)."""
    return load_kernel(SOURCE, library_path(), FLAGS, _bind, build_missing)


def build(lib: Path | None = None) -> int:
    """Compile the kernel into ``lib`` (default :func:`library_path`) in this process, atomically;
    returns 0 on success."""
    return compile_into(SOURCE, library_path() if lib is None else lib, FLAGS)


def _ptr(a: np.ndarray | None) -> int | None:
    return None if a is None else a.ctypes.data


def mu3_upper(lib: ctypes.CDLL, M: np.ndarray) -> np.ndarray:
    """:func:`~schedgen.analysis.margins.mu.mu_upper` of a (K, 3, 3) batch by the kernel."""
    M = np.ascontiguousarray(M, dtype=complex)
    out = np.empty(M.shape[0])
    lib.mu3_upper(M.shape[0], M.view(np.float64).reshape(-1), out)
    return out


def mu3_polish(lib: ctypes.CDLL, M: np.ndarray, iters: int, x0: np.ndarray | None, rtol: float,
               below: np.ndarray | None, restart: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~schedgen.analysis.margins.mu.mu_polish` of a (K, 3, 3) batch by the kernel: bounds,
    scalings and a mask of the matrices the kernel left to numpy (an ill-defined top pair)."""
    M = np.ascontiguousarray(M, dtype=complex)
    K = M.shape[0]
    x0c = None if x0 is None else np.ascontiguousarray(x0, dtype=float)
    bc = None if below is None else np.ascontiguousarray(np.broadcast_to(below, (K,)), dtype=float)
    out, x, ok = np.empty(K), np.empty((K, 3)), np.empty(K, np.uint8)
    lib.mu3_polish(K, M.view(np.float64).reshape(-1), _ptr(x0c), int(iters), float(rtol), _ptr(bc), int(bool(restart)),
                   out, x.reshape(-1), ok)
    return out, x, ok == 0


#: Closed loops of larger order than this (or with more than 3 inputs or states) stay in numpy.
NZ_MAX = 64


def _i(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


def _f(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _as_u8(a: np.ndarray | None) -> np.ndarray | None:
    """``a`` as contiguous uint8; a bool array is viewed, not converted (the same bytes)."""
    if a is None:
        return None
    a = np.ascontiguousarray(a)
    return a.view(np.uint8) if a.dtype == np.bool_ else a.astype(np.uint8)


class Modal:
    """The closed loop's modal form (compute.py's ``_ClosedLoop``) handed to the kernel, and the
    coarse grid and the searches of the margins on it (one point, or one bracket, at a time).

    Parameters
    ----------
    lib : ctypes.CDLL
        The kernel (:data:`LIB`).
    lam : ndarray
        Closed-loop poles, (P, nz).
    CV, VB : tuple of ndarray
        ``(C V, V^-1 B)`` per break point: input (P, m, nz), (P, nz, m); output (P, n, nz), (P, nz, n).
    c_skew : float
        ``(sigma - 1) / 2``.
    """

    def __init__(self, lib: ctypes.CDLL, lam: np.ndarray, CV: tuple[np.ndarray, np.ndarray],
                 VB: tuple[np.ndarray, np.ndarray], c_skew: float) -> None:
        self.lib = lib
        self._keep = [np.ascontiguousarray(a, dtype=complex) for a in (lam, *CV, *VB)]
        lam_, cv0, cv1, vb0, vb1 = self._keep
        self.m, self.n = cv0.shape[1], cv1.shape[1]
        self.s = _ModalStruct(lam_.shape[1], self.m, self.n, lam_.ctypes.data, cv0.ctypes.data, cv1.ctypes.data,
                              vb0.ctypes.data, vb1.ctypes.data, float(c_skew))
        self.ref = ctypes.byref(self.s)

    @staticmethod
    def supports(nz: int, m: int, n: int) -> bool:
        """Whether the kernel handles a closed loop of order ``nz`` with ``m`` inputs, ``n`` states."""
        return nz <= NZ_MAX and m <= 3 and n <= 3

    def coarse(self, pts: np.ndarray, W: np.ndarray) -> tuple[Any, ...]:
        """Diagonals of ``S_I``, ``S_O`` (P, F, m), (P, F, n) and Osborne bounds of ``S + c I``
        (P, F) each, at the points ``pts`` and their frequencies ``W`` (P, F); and per break point
        the diagonal entries' ``(log |L|, Im L / |L|, Re L < 0, |S_ii + c|)`` (``L = 1 / S_ii - 1``;
        compute.py's ``_crossing_parts``)."""
        P, F = W.shape
        dI, dO = np.empty((P, F, self.m), complex), np.empty((P, F, self.n), complex)
        muI, muO = np.empty((P, F)), np.empty((P, F))
        parts = [(np.empty((P, F, q)), np.empty((P, F, q)), np.empty((P, F, q), np.uint8), np.empty((P, F, q)))
                 for q in (self.m, self.n)]
        self.lib.m_coarse(self.ref, P, _i(pts), F, _f(W), dI.view(np.float64), dO.view(np.float64), muI, muO,
                          *parts[0], *parts[1])
        parts = [(fg, fp, neg.view(bool), dk) for fg, fp, neg, dk in parts]
        return dI, dO, muI, muO, parts

    def peak(self, code: np.ndarray, kind: np.ndarray, pts: np.ndarray, ch: np.ndarray, sign: np.ndarray | None,
             x: np.ndarray, f: np.ndarray, iters: int = 14, ftol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
        """:func:`~schedgen.analysis.margins.frequency.peak_refine` of ``sign * g(log w)`` per
        bracket, ``g`` by ``code``: 0 ``log |L_i|``, 1 ``Im L_i / |L_i|``, 2 ``|S_ii + c|``, 3 the
        Osborne bound of ``S + c I``; ``kind`` 0 input, 1 output."""
        x, f = _f(x).copy(), _f(f).copy()
        self.lib.m_peak(self.ref, x.shape[0], _i(code), _i(kind), _i(pts), _i(ch), _ptr(None if sign is None else _f(sign)),
                        x, f, int(iters), float(ftol))
        return x[:, 1].copy(), f[:, 1].copy()

    def roots(self, code: np.ndarray, kind: np.ndarray, pts: np.ndarray, ch: np.ndarray, a: np.ndarray, b: np.ndarray,
              fa: np.ndarray, fb: np.ndarray, iters: int = 80) -> np.ndarray:
        """:func:`~schedgen.analysis.margins.frequency.illinois` per bracket (``code`` 0 or 1, as
        in :meth:`peak`)."""
        a, b, fa, fb = (_f(v).copy() for v in (a, b, fa, fb))
        self.lib.m_illinois(self.ref, a.size, _i(code), _i(kind), _i(pts), _i(ch), a, b, fa, fb, int(iters))
        return b

    def polish_peak(self, which: int, pts: np.ndarray, t0: np.ndarray, h: np.ndarray,
                    warm: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """compute.py's ``polish_peak`` (3 x 3 ``S + c I``): peak log w and value per point, and
        a mask of the points left to numpy (an ill-defined top singular pair on the way)."""
        K = pts.size
        t, v, ok = np.full(K, np.nan), np.full(K, np.nan), np.empty(K, np.uint8)
        self.lib.m_polish_peak(self.ref, K, int(which), _i(pts), _f(t0), _f(h), int(warm), t, v, ok)
        return t, v, ok == 0


def local_max(lib: ctypes.CDLL, f: np.ndarray, jl: np.ndarray, jr: np.ndarray, sign: float = 1.0,
              limit: float = 0.0, extra: np.ndarray | None = None,
              keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """compute.py's ``_local_maxima`` of ``sign * f`` (P, F, C) by the kernel: where ``keep``
    holds, or (``keep`` None) where ``_near_misses`` keeps a sample (``-limit < sign f < 0`` and
    ``extra``). Returns ``(pt, k, ch)`` in ``np.nonzero``'s order."""
    f = _f(f)
    P, F, C = f.shape
    u8 = [_as_u8(a) for a in (extra, keep)]
    out = [np.empty(max(P * max(F - 2, 0) * C, 1), np.int64) for _ in range(3)]
    cnt = lib.m_local_max(P, F, C, f, float(sign), float(limit), _ptr(u8[0]), _ptr(u8[1]), _i(jl), _i(jr), *out)
    return out[0][:cnt], out[1][:cnt], out[2][:cnt]


def near_misses(lib: ctypes.CDLL, f: np.ndarray, jl: np.ndarray, jr: np.ndarray, limit: float,
                extra: np.ndarray | None = None) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """:func:`local_max` with ``_near_misses``' keep for ``sign = +1`` and ``-1`` in one pass:
    ``((pt, k, ch) for +1, (pt, k, ch) for -1)``, each in ``np.nonzero``'s order."""
    f = _f(f)
    P, F, C = f.shape
    size = max(P * max(F - 2, 0) * C, 1)
    out = [np.empty(size, np.int64) for _ in range(6)]
    n1 = np.zeros(1, np.int64)
    n0 = lib.m_near_misses(P, F, C, f, float(limit), _ptr(_as_u8(extra)), _i(jl), _i(jr), *out, n1)
    n1 = int(n1[0])
    return (out[0][:n0], out[1][:n0], out[2][:n0]), (out[3][:n1], out[4][:n1], out[5][:n1])


def sign_changes(lib: ctypes.CDLL, f: np.ndarray, neg: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """compute.py's bracket scan by the kernel: ``(pt, k, ch)`` where ``f`` (P, F, C) changes sign
    from sample ``k`` to ``k + 1``, both finite (and, with ``neg``, ``neg`` at one of them)."""
    f = _f(f)
    P, F, C = f.shape
    negc = _as_u8(neg)
    out = [np.empty(max(P * max(F - 1, 0) * C, 1), np.int64) for _ in range(3)]
    cnt = lib.m_sign_changes(P, F, C, f, _ptr(negc), *out)
    return out[0][:cnt], out[1][:cnt], out[2][:cnt]


def peak_select(lib: ctypes.CDLL, g: np.ndarray, jl: np.ndarray, jr: np.ndarray, share: float,
                others: int) -> tuple[np.ndarray, ...]:
    """compute.py's choice of disk-margin peaks by the kernel: the highest sample per (point,
    channel), (P, C), and ``(pt, k, ch)`` of up to ``others`` further local maxima each."""
    g = _f(g)
    P, F, C = g.shape
    top = np.empty((P, C), np.int64)
    out = [np.empty(max(P * C * others, 1), np.int64) for _ in range(3)]
    cnt = lib.m_peak_select(P, F, C, g, _i(jl), _i(jr), float(share), int(others), top, *out)
    return top, out[0][:cnt], out[1][:cnt], out[2][:cnt]


#: The kernel for this process (None: numpy). Settled at import (module docstring).
LIB: ctypes.CDLL | None = load()

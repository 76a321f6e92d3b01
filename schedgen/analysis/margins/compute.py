"""Stability margins of the LQR PI loops at the plant input and output break points (METHOD §4).

The controller seen from the break points is the LQR PI law with the reference model and the
commands at zero:

.. math::

    \\dot e = C_p x_m + D_p u_a, \\qquad u_c = -K_I e - K_P^x x_m,

where ``x_m`` are the measured plant states (the plant states through optional sensor dynamics
and delays), ``u_c`` the commanded inputs, which reach the plant through optional actuator
dynamics and delays, and ``u_a`` the surface positions they produce. The regulated output is
measured on the aircraft (an accelerometer's ``nz`` sees the surface where it is, as in
``schedgen simulate`` and :func:`schedgen.design.tune.closed_loop`), so its feedthrough ``D_p``
acts on ``u_a``, after the actuators and delays: it is on the plant side of the input break
point. Actuators, sensors and delays enter here only: the design did not see them.

Everything is batched over the ``N`` grid points and vectorized over frequencies (numpy).
Without delays the sensitivities are evaluated in the modal form of the closed loop,
``S(jw) = I + sum_k W_k / (jw - lambda_k)`` with residue matrices ``W_k`` formed once per point
(:class:`_ClosedLoop`; points with an ill-conditioned eigenvector matrix, and every point when
delays are configured, use the return difference ``(I - K H(jw))^-1``). Where the modal form is
used and the loop has at most three inputs and three states, the compiled kernel
(:mod:`~schedgen.analysis.margins.kernel`, when built) takes the coarse sweep and every search
below, one point or bracket at a time, with the same steps as the numpy code (the numpy code is
the fallback and the tests' oracle; the two agree within 1e-9 relative, rounding). Either way
each point's computation is independent of the other points in its batch.

Conventions
-----------
With ``H(s)`` the path from the commanded inputs to the measured states (actuators, delays, plant,
sensors) and ``K(s)`` the controller from the measured states to the commanded inputs, the loop
transfer matrices with negative-feedback sign are ``L_I = -K H`` (broken at the plant input) and
``L_O = -H K`` (broken at the measured states). The loop-at-a-time loop of channel ``i`` (the other
channels closed) is ``L_i = 1 / S_ii - 1`` with ``S = (I + L)^{-1}`` (a Schur-complement identity),
so one inverse per frequency gives every channel.

* Gain margins: the loop-at-a-time gain ``k`` at which ``1 + k L_i(jw) = 0`` for some ``w >= 0``
  (phase crossovers, and ``w = 0`` when ``L_i(0)`` is finite and negative). Lower: 20 log10 of the
  largest such ``k < 1`` (``-inf`` if none); upper: the smallest ``k > 1`` (``+inf`` if none).
* Phase margin: ``angle(-L_i)`` at the gain crossover (``|L_i| = 1``) with the smallest ``|PM|``;
  delay margin: the minimum over crossovers of ``(PM mod 360 deg) / w_c`` in rad / (rad/s).
* Disk margins (Seiler, Packard & Gahinet, IEEE CSM 2020; Blight et al. 1994): loop at a time
  ``alpha = 1 / max_w |S_ii + (sigma - 1)/2|``; all loops at once ``alpha = 1 / max_w mu(S +
  (sigma - 1)/2 I)`` for a diagonal complex perturbation. ``mu`` is replaced by its D-scaled upper
  bound ``inf_D sigma_max(D M D^-1)``: Osborne (Frobenius) balancing, which is the exact optimum for
  2 x 2 matrices, optimized by damped Newton steps on ``log D`` for larger ones (forward-difference
  Hessian, closed-form top singular pair for 3 x 3; :func:`~schedgen.analysis.margins.mu.mu_polish`).
  The bound is exact for up to three loops at the optimum,
  otherwise >= mu, so the multiloop disk margin is conservative.

Frequencies come from each point's own open- and closed-loop poles (the closed-loop poles are the
zeros of the return difference), log-spaced over their magnitude span widened 100 times each way,
plus points at and around each pole magnitude, plus a linear grid of spacing ``1 / tau_max`` when
delays are configured (so the phase of a delay turns by at most 1 rad per step). Every gain and
phase crossing found on that grid is refined on the exact frequency response (Illinois regula
falsi in ``log w``). A pair of crossings can also hide between two samples (``|L|`` poking above
1 for a few percent of frequency near a lightly damped mode): every sampled extremum of ``log |L|``
within 20 dB of 0 dB, and of the phase within 45 deg of -180 deg, that turns back towards its side
is refined too, and splits into two brackets when it reaches the other side. Disk-margin peaks
are refined by a safeguarded parabolic search from the highest sample and from the next two
sampled local maxima of at least half of it (the highest sample may lie on the flank of a lower
peak); for three or more loops the optimized bound's own peak is bracketed from Osborne's (walking
uphill with doubling steps: the two peaks need not coincide) and refined, with a few warm-started
Newton steps on the D-scaling per frequency and a full optimization at the peak. The optimized
bound can have two peaks under one of Osborne's, the higher possibly between samples: the coarse
samples where Osborne's bound exceeds the best optimized peak found are polished (branch and
bound: the optimized bound never exceeds Osborne's), and the peak is searched again from the
highest polished sample that beats it, or that is a local maximum within 2 % of it away from the
peaks already searched. Disk-margin suprema approached at ``w -> 0`` (exact
DC sensitivities from the closed loop) and ``w -> inf`` (``S -> I``) are included.

Measured against a 4x denser coarse grid (480 frequencies) on the F-16 (1,600 and 900 points, two
c.g.s) and Aerosonde (625 points, with delays) envelopes: every margin, loop at a time and
multiloop, agrees to 2e-9 relative; the 3-loop multiloop disk margin also agrees to 1e-8 with an
independent scipy search (tests).

Closed-loop stability
---------------------
The nominal closed loop (actuators and sensors included, delays excluded) is stable when all
eigenvalues have ``Re < -1e-10 (1 + |lambda|)``. With delays configured the delay-free loop must
be stable and, by the argument principle applied to ``det(I + L(s))`` (whose poles, the open-loop
poles, do not depend on the delays), the number of right-half-plane closed-loop poles with delays
is ``-(1/pi) * Delta arg [det(I + L_tau(jw)) / det(I + L_0(jw))]`` over ``w`` from the bottom to
the top of the grid; the point is flagged unstable unless that phase change rounds to zero turns.
An unstable closed loop gets margins of 0 (crossover frequencies NaN) and ``stable = 0``.
"""


from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from schedgen.analysis.margins import kernel as _kernel
from schedgen.analysis.margins.disk import disk_to_gain_phase
from schedgen.analysis.margins.frequency import (
    CHUNK,
    Resolvent,
    channel_response,
    channel_table,
    illinois,
    peak_refine,
)
from schedgen.analysis.margins.mu import mu_polish, mu_upper
from schedgen.analysis.margins.results import FIELDS, MarginFailure, MarginResult
from schedgen.analysis.margins.spec import Dynamics, MarginsSpec
from schedgen.errors import DesignError

__all__ = ["compute_margins"]

#: Evaluate delay-free sensitivities in the closed loop's modal form (see :class:`_ClosedLoop`);
#: False: by the return difference ``(I - K H)^-1`` at every frequency (the independent path the
#: tests compare against).
MODAL = True


class _Lazy:
    """A :class:`Resolvent` built at its first call (its eigendecompositions are wasted where the
    modal form and the kernel answer everything)."""

    def __init__(self, make: Callable[[], Resolvent]) -> None:
        self._make: Callable[[], Resolvent] = make
        self._r: Resolvent | None = None

    def __call__(self, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        if self._r is None:
            self._r = self._make()
        return self._r(idx, w)


@dataclass
class _Loop:
    """The loop pieces of the stable, valid points, and exact frequency responses of them."""

    plant: _Lazy  # (Resolvent) (jwI - A_p)^-1 B_p: commanded-free plant, (n, m)
    ctrl: _Lazy  # controller x_m -> u_c, (m, n)
    feed: _Lazy  # controller u_a -> u_c through the regulated outputs' feedthrough D_p, (m, m)
    act: tuple[np.ndarray, np.ndarray]  # (coefficients (m, 3), delays (m,))
    sens: tuple[np.ndarray, np.ndarray]  # (coefficients (n, 3), delays (n,))
    skew: float

    def responses(self, idx: np.ndarray, w: np.ndarray, delays: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(S_I, S_O, I - K H)`` at flat (point, w) pairs."""
        a = channel_response(*self.act, w, delays)
        s = channel_response(*self.sens, w, delays)
        # complex products in a fixed operand order whatever the batch size: numpy evaluates
        # ``x * f()`` in place as ``f() * x`` when ``f()``'s temporary is 256 KiB or more
        # (temporary elision), and the swapped complex product can round differently
        P = self.plant(idx, w)
        H = s[:, :, None] * P * a[:, None, :]
        Kc = self.ctrl(idx, w)
        m = H.shape[2]
        # return difference I + L_I (u_c -> actuators -> plant and D_p -> u_c); with this R,
        # S_O = I + H R^-1 K_c is the output break with the u_a -> D_p path closed (push-through)
        R = np.eye(m) - Kc @ H - self.feed(idx, w) * a[:, None, :]
        SI = _inv_small(R)
        SO = H @ (SI @ Kc)
        n = SO.shape[1]
        SO[:, np.arange(n), np.arange(n)] += 1.0
        return SI, SO, R

    # The delay-free loop's sensitivities are rational: S_I = I + C_o (sI - A_cl)^-1 B_o and
    # S_O = I + C_m (sI - A_cl)^-1 B_m. With the closed loop diagonalized once per point, one
    # entry costs a sum over the closed-loop poles and no inverse: used (when no delays are
    # configured) at the points whose eigenvector matrix is well conditioned.
    fast: "_ClosedLoop | None" = None

    def sensitivity(self, which: int, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``S_I`` (``which = 0``) or ``S_O`` (1) at flat (point, w) pairs."""
        if self.fast is None:
            return self.responses(idx, w)[which]
        return self.fast.apply(which, idx, w, lambda i, ww: self.responses(i, ww)[which])

    def diagonal(self, kind: np.ndarray, ch: np.ndarray, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Loop-at-a-time ``S_ii`` for entries of kind 0 (input) / 1 (output), channel ``ch``."""
        res = np.empty(idx.size, complex)
        for kd in (0, 1):
            sel = np.nonzero(kind == kd)[0]
            if not sel.size:
                continue
            if self.fast is None:
                S = self.responses(idx[sel], w[sel])[kd]
                res[sel] = S[np.arange(sel.size), ch[sel], ch[sel]]
            else:
                res[sel] = self.fast.entry(kd, ch[sel], idx[sel], w[sel],
                                           lambda i, ww, c, kd=kd: self.responses(i, ww)[kd][np.arange(i.size), c, c])
        return res


class _ClosedLoop:
    """Modal form of the delay-free closed loop: ``C V``, ``V^-1 B`` for both break points."""

    def __init__(self, lam: np.ndarray, V: np.ndarray, Bo, Co, Bm, Cm, cond_limit: float = 1e6) -> None:
        self.good, Vi = _well_conditioned(V, cond_limit)
        V = np.where(self.good[:, None, None], V, np.eye(V.shape[-1]))
        self.lam = lam
        self.CV = (Co @ V, Cm @ V)
        self.VB = (Vi @ Bo, Vi @ Bm)

    def apply(self, which: int, idx: np.ndarray, w: np.ndarray, slow) -> np.ndarray:
        g = self.good[idx]
        if g.all():
            return self._full(which, idx, w)
        q = self.CV[which].shape[1]
        out = np.empty((idx.size, q, q), complex)
        gi, bi = np.nonzero(g)[0], np.nonzero(~g)[0]
        out[gi] = self._full(which, idx[gi], w[gi])
        out[bi] = slow(idx[bi], w[bi])
        return out

    def _full(self, which: int, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        r = 1.0 / (1j * w[:, None] - self.lam[idx])
        S = (self.CV[which][idx] * r[:, None, :]) @ self.VB[which][idx]
        q = S.shape[1]
        S[:, np.arange(q), np.arange(q)] += 1.0
        return S

    def grid(self, which: int, idx: np.ndarray, W: np.ndarray, slow) -> np.ndarray:
        """``S`` at every frequency of each point's row of ``W`` (P, F): (P, F, q, q).

        ``S(jw) = I + sum_k W_k / (jw - lambda_k)`` with the residue matrices ``W_k = (C V)_:k
        (V^-1 B)_k:`` formed once per point: one batched matrix product per point, no gathers.
        """
        P, F = W.shape
        CV, VB = self.CV[which][idx], self.VB[which][idx]
        q, nz = CV.shape[1], CV.shape[2]
        res = (CV.transpose(0, 2, 1)[:, :, :, None] * VB[:, :, None, :]).reshape(P, nz, q * q)
        r = 1.0 / (1j * W[:, :, None] - self.lam[idx][:, None, :])
        S = (r @ res).reshape(P, F, q, q)
        S[:, :, np.arange(q), np.arange(q)] += 1.0
        bad = np.nonzero(~self.good[idx])[0]
        if bad.size:
            S[bad] = slow(np.repeat(idx[bad], F), W[bad].ravel()).reshape(bad.size, F, q, q)
        return S

    def entry(self, which: int, ch: np.ndarray, idx: np.ndarray, w: np.ndarray, slow) -> np.ndarray:
        g = self.good[idx]
        out = np.empty(idx.size, complex)
        gi, bi = np.nonzero(g)[0], np.nonzero(~g)[0]
        if gi.size:
            i, c = idx[gi], ch[gi]
            r = 1.0 / (1j * w[gi, None] - self.lam[i])
            out[gi] = 1.0 + (self.CV[which][i, c, :] * r * self.VB[which][i, :, c]).sum(axis=1)
        if bi.size:
            out[bi] = slow(idx[bi], w[bi], ch[bi])
        return out


def _well_conditioned(V: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Where ``cond_2(V) < limit`` (the 2-norm condition number, by the SVD), and ``V^-1`` there
    (the identity elsewhere), batched.

    ``kappa = ||V||_F ||V^-1||_F`` bounds it from both sides, ``cond_2 <= kappa <= nz cond_2``,
    from the inverse that is needed anyway: only where ``kappa`` falls between ``limit / 2`` and
    ``2 nz limit`` does the SVD decide (the factors of 2 put the rounding of either estimate,
    ``eps cond`` relative, beyond doubt), so the outcome is the SVD test's at every point and
    ``V^-1`` is the inverse of each good ``V`` bit for bit.
    """
    nz = V.shape[-1]
    eye = np.eye(nz)
    try:
        Vi = np.linalg.inv(V)
    except np.linalg.LinAlgError:  # an exactly singular V somewhere: the SVD test everywhere
        good = np.linalg.cond(V) < limit
        return good, np.linalg.inv(np.where(good[:, None, None], V, eye))
    kappa = np.linalg.norm(V, axis=(1, 2)) * np.linalg.norm(Vi, axis=(1, 2))
    good = kappa < 0.5 * limit
    unsure = ~good & ~(kappa > 2.0 * nz * limit)  # (NaN: unsure)
    if unsure.any():
        good[unsure] = np.linalg.cond(V[unsure]) < limit
    return good, np.where(good[:, None, None], Vi, eye)


#: Sampled extrema of the crossing functions refined for a crossing hidden between two grid
#: points: |L| within 20 dB of 1 (log |L| within ln 10), the phase within 45 deg of -180 deg (sin).
_NEAR_GAIN = math.log(10.0)
_NEAR_PHASE = math.sin(math.radians(45.0))
#: Sampled local maxima of a disk-margin peak function refined besides the highest: those at
#: least this share of it, the _PEAK_OTHERS highest of them.
_PEAK_SHARE = 0.5
_PEAK_OTHERS = 2
#: D-scaling steps per evaluation of the optimized bound while its peak is searched (warm-started
#: from the scaling found at the previous frequency).
WARM_STEPS = 5
#: A polished coarse sample within this share of the highest optimized peak found, away from the
#: peaks searched, is searched from too (a twin peak between samples; see ``_compute``).
_TWIN = 0.02


def _distinct_neighbours(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample of the sorted rows of ``W`` (P, F), the nearest samples at a distinct frequency
    to the left and right (-1 and F where there are none): the grid has duplicate frequencies
    (conjugate poles, clipped delay points). Samples within 1e-9 relative count as one."""
    P, F = W.shape
    cols = np.broadcast_to(np.arange(F), (P, F))
    new = np.ones((P, F), bool)
    new[:, 1:] = W[:, 1:] > W[:, :-1] * (1.0 + 1e-9)
    start = np.maximum.accumulate(np.where(new, cols, 0), axis=1)  # first sample of each run
    last = np.ones((P, F), bool)
    last[:, :-1] = new[:, 1:]
    end = np.minimum.accumulate(np.where(last, cols, F - 1)[:, ::-1], axis=1)[:, ::-1]  # its last sample
    return start - 1, end + 1


def _local_maxima(g: np.ndarray, keep: np.ndarray, jl: np.ndarray, jr: np.ndarray) -> tuple[np.ndarray, ...]:
    """Interior sampled local maxima ``(pt, k, ch)`` of ``g`` (P, F, C) where ``keep`` holds.

    Not below either distinct neighbour (:func:`_distinct_neighbours` ``jl``, ``jr``) and above at
    least one of them; only the first of duplicate frequencies.
    """
    if _kernel.LIB is not None:  # the same scan, compiled (no (P, F, C) temporaries)
        return _kernel.local_max(_kernel.LIB, g, jl, jr, keep=keep)
    F = g.shape[1]
    mid = g[:, 1:-1]
    # raw neighbours first: a superset of the test on distinct ones (a duplicate equals its twin)
    pt, k, ch = np.nonzero(keep[:, 1:-1] & (mid >= g[:, :-2]) & (mid >= g[:, 2:]))
    k = k + 1
    left, right = jl[pt, k], jr[pt, k]
    v, vl, vr = g[pt, k, ch], g[pt, np.maximum(left, 0), ch], g[pt, np.minimum(right, F - 1), ch]
    ok = (left == k - 1) & (left >= 0) & (right < F) & (v >= vl) & (v >= vr) & ((v > vl) | (v > vr))
    return pt[ok], k[ok], ch[ok]


def _near_misses(f: np.ndarray, jl: np.ndarray, jr: np.ndarray, limit: float,
                 extra: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Interior sampled extrema of ``f`` (P, F, C) that turn back before reaching zero.

    A local maximum below zero or a local minimum above it, within ``limit`` of zero (its distinct
    neighbours are then on its side of zero: otherwise the sign change is already a bracket).
    Returns the point, sample and channel indices and the sign that turns the extremum into a
    maximum of ``sign * f`` pointing up to zero.
    """
    found = []
    if _kernel.LIB is not None:  # the same scans, compiled, both signs in one pass
        for sign, (pt, k, ch) in zip((1.0, -1.0), _kernel.near_misses(_kernel.LIB, f, jl, jr, limit, extra)):
            found.append((pt, k, ch, np.full(pt.size, sign)))
        return tuple(np.concatenate(x) for x in zip(*found))
    for sign in (1.0, -1.0):
        g = sign * f
        keep = (g < 0) & (g > -limit)
        if extra is not None:
            keep &= extra
        pt, k, ch = _local_maxima(g, keep, jl, jr)
        found.append((pt, k, ch, np.full(pt.size, sign)))
    return tuple(np.concatenate(x) for x in zip(*found))


def _highest_per_group(group: np.ndarray, value: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` largest ``value`` of each ``group`` (largest first within a group)."""
    order = np.lexsort((-value, group))
    g = group[order]
    return order[np.arange(order.size) - np.searchsorted(g, g, side="left") < count]


def _within(pts: np.ndarray, t: np.ndarray, qpts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """For each query ``(qpts, [lo, hi])``, whether some ``t`` of the same point lies in ``[lo, hi]``."""
    order = np.argsort(pts, kind="stable")
    ps, ts = pts[order], t[order]
    first, last = np.searchsorted(ps, qpts, "left"), np.searchsorted(ps, qpts, "right")
    hit = np.zeros(qpts.size, bool)
    for j in range(int((last - first).max(initial=0))):
        k = first + j
        ok = k < last
        tk = ts[np.minimum(k, ps.size - 1)]
        hit |= ok & (tk >= lo) & (tk <= hi)
    return hit


def _crossing_parts(d: np.ndarray, c_skew: float) -> tuple[np.ndarray, ...]:
    """Coarse functions of the diagonal entries ``d = S_ii``: ``log |L|`` and ``Im L / |L|`` (the
    gain and phase crossing functions, ``L = 1 / d - 1``), ``Re L < 0``, and ``|d + c|``."""
    L = 1.0 / d - 1.0
    mag = np.abs(L)
    return np.log(mag), L.imag / mag, L.real < 0, np.sqrt((d.real + c_skew) ** 2 + d.imag ** 2)


def _split(in_c: np.ndarray, kernel, numpy) -> tuple[np.ndarray, ...]:  # type: ignore[no-untyped-def]
    """``kernel(c)`` for the entries ``c`` where ``in_c`` holds, ``numpy(r)`` for the others,
    each returning a tuple of per-entry arrays; merged in entry order."""
    c, r = np.nonzero(in_c)[0], np.nonzero(~in_c)[0]
    parts = [(c, kernel(c)) if c.size else None, (r, numpy(r)) if r.size or not c.size else None]
    first = next(p for p in parts if p is not None)[1]
    out = tuple(np.empty(in_c.size, dtype=np.asarray(a).dtype) for a in first)
    for p in parts:
        if p is not None:
            for o, a in zip(out, p[1]):
                o[p[0]] = a
    return out


def _inv_small(R: np.ndarray) -> np.ndarray:
    """Batched inverse, closed form for 1 x 1 and 2 x 2 (the common loop sizes)."""
    q = R.shape[-1]
    if q == 1:
        return 1.0 / R
    if q == 2:
        det = R[:, 0, 0] * R[:, 1, 1] - R[:, 0, 1] * R[:, 1, 0]
        out = np.empty_like(R)
        out[:, 0, 0], out[:, 1, 1] = R[:, 1, 1], R[:, 0, 0]
        out[:, 0, 1], out[:, 1, 0] = -R[:, 0, 1], -R[:, 1, 0]
        return out / det[:, None, None]
    return np.linalg.inv(R)


def _block_diag_ss(names: Sequence[str], table: Mapping[str, Dynamics]) -> tuple[np.ndarray, ...]:
    """Block-diagonal realization (A, B, C, D) of the per-channel dynamics (ideal: D = 1)."""
    blocks = [table[nm].state_space() if nm in table else None for nm in names]
    q = sum(b[0].shape[0] for b in blocks if b is not None)
    c = len(names)
    A, B, C, D = np.zeros((q, q)), np.zeros((q, c)), np.zeros((c, q)), np.zeros((c, c))
    k = 0
    for i, b in enumerate(blocks):
        if b is None:
            D[i, i] = 1.0
            continue
        r = b[0].shape[0]
        A[k : k + r, k : k + r], B[k : k + r, i : i + 1], C[i : i + 1, k : k + r] = b
        k += r
    return A, B, C, D


def _closed_loop(Ap, Bp, Dp, Ak, Bk, Ck, Dk, act_ss, sens_ss):
    """Delay-free closed loop and the DC sensitivities ``S_I(0)``, ``S_O(0)`` (batched).

    States: plant, actuators, sensors, integrators. ``w`` (the plant-input break signal) drives
    the actuators; ``u_c = C_o z``; the input sensitivity is ``I + C_o (sI - A_cl)^-1 B_o`` and
    the output one ``I + C_m (sI - A_cl)^-1 B_m`` (disturbance added to the measured states).
    The integrators see the actuator outputs through ``Dp`` (module docstring).
    """
    Aa, Ba, Ca, Da = act_ss
    As, Bs, Cs, Ds = sens_ss
    N, n, m = Bp.shape
    p, na, ns = Ak.shape[1], Aa.shape[0], As.shape[0]
    nz = n + na + ns + p
    ix, ia, is_, ie = slice(0, n), slice(n, n + na), slice(n + na, n + na + ns), slice(n + na + ns, nz)
    Ao = np.zeros((N, nz, nz))
    Ao[:, ix, ix] = Ap
    Ao[:, ix, ia] = Bp @ Ca
    Ao[:, ia, ia] = Aa
    Ao[:, is_, ix] = Bs
    Ao[:, is_, is_] = As
    Ao[:, ie, ix] = Bk @ Ds
    Ao[:, ie, is_] = Bk @ Cs
    Ao[:, ie, ie] = Ak
    Ao[:, ie, ia] = Dp @ Ca
    Bo = np.zeros((N, nz, m))
    Bo[:, ix] = Bp @ Da
    Bo[:, ia] = Ba
    Bo[:, ie] = Dp @ Da
    Co = np.zeros((N, m, nz))
    Co[:, :, ix] = Dk @ Ds
    Co[:, :, is_] = Dk @ Cs
    Co[:, :, ie] = Ck
    Cm = np.zeros((N, n, nz))
    Cm[:, :, ix] = Ds
    Cm[:, :, is_] = Cs
    Bm = Bo @ Dk
    Bm[:, ie] += Bk
    Acl = Ao + Bo @ Co
    return Acl, Bo, Co, Bm, Cm



def _check_shapes(A_p, B_p, C_p, D_p, K_I, K_Px, m_names: int, n_names: int) -> tuple[int, int, int, int]:
    arrs = {"A_p": A_p, "B_p": B_p, "C_p": C_p, "D_p": D_p, "K_I": K_I, "K_Px": K_Px}
    for k, v in arrs.items():
        if v.ndim != 3:
            raise DesignError(f"compute_margins: {k} has shape {v.shape}, expected a stack (N, rows, cols)")
    N, n, m, p = A_p.shape[0], A_p.shape[1], B_p.shape[2], C_p.shape[1]
    expected = {"A_p": (N, n, n), "B_p": (N, n, m), "C_p": (N, p, n), "D_p": (N, p, m), "K_I": (N, m, p), "K_Px": (N, m, n)}
    for k, v in arrs.items():
        if v.shape != expected[k]:
            raise DesignError(f"compute_margins: {k} has shape {v.shape}, expected {expected[k]}")
    if (m_names, n_names) != (m, n):
        raise DesignError(f"compute_margins: {m_names} input names and {n_names} state names for a loop with {m} inputs and {n} states")
    return N, n, m, p


def compute_margins(
    A_p: np.ndarray,
    B_p: np.ndarray,
    C_p: np.ndarray,
    D_p: np.ndarray,
    K_I: np.ndarray,
    K_Px: np.ndarray,
    input_names: Sequence[str],
    state_names: Sequence[str],
    spec: MarginsSpec | None = None,
    *,
    n_frequencies: int = 120,
) -> MarginResult:
    """Stability margins of an LQR PI loop at every grid point.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : ndarray
        Design plant, shapes (N, n, n), (N, n, m), (N, p, n), (N, p, m).
    K_I, K_Px : ndarray
        Integral and state gains, (N, m, p) and (N, m, n). Rows containing NaN anywhere are
        undesigned points: their results are NaN and ``meets_requirements`` is 0.
    input_names, state_names : sequence of str
        Names of the loop's inputs and states (to look up actuators, sensors and delays; names
        in ``spec`` that are not in this loop are ignored).
    spec : MarginsSpec, optional
        Parsed ``[margins]`` section (defaults when omitted).
    n_frequencies : int
        Log-spaced coarse frequencies per point (pole-magnitude and delay points are added).
        Crossings and peaks are refined and features narrower than the grid are searched for
        (module docstring), so results change by less than 1e-8 relative from 120 to 480
        (measured 2e-9 on the bundled aircraft's envelopes).

    Returns
    -------
    MarginResult
    """
    spec = spec or MarginsSpec()
    arrs = [np.asarray(x, dtype=float) for x in (A_p, B_p, C_p, D_p, K_I, K_Px)]
    N, n, m, p = _check_shapes(*arrs, len(input_names), len(state_names))
    A_p, B_p, C_p, D_p, K_I, K_Px = arrs
    sigma = float(spec.disk_skew)
    c_skew = 0.5 * (sigma - 1.0)

    out = {k: np.full((N, m), np.nan) for k in FIELDS if k.startswith("input_")}
    out.update({k: np.full((N, n), np.nan) for k in FIELDS if k.startswith("output_")})
    out.update({k: np.full(N, np.nan) for k in FIELDS if k.startswith("multiloop_")})
    stable_out = np.zeros(N, dtype=np.int8)

    valid = np.ones(N, dtype=bool)
    for x in arrs:
        valid &= np.isfinite(x.reshape(N, -1)).all(axis=1)
    vidx = np.nonzero(valid)[0]

    act_coef, act_tau = channel_table(input_names, spec.actuators, spec.delays)
    sens_coef, sens_tau = channel_table(state_names, spec.sensors, spec.sensor_delays)
    tau_max = float(max(act_tau.max(initial=0.0), sens_tau.max(initial=0.0)))

    gm_w = {f"{pre}_{q}": np.full((N, c), np.nan) for pre, c in (("input", m), ("output", n))
            for q in ("gm_lower_db", "gm_upper_db")}
    with np.errstate(all="ignore"):
        if vidx.size:
            stable_v = _compute(
                out, vidx, A_p[vidx], B_p[vidx], C_p[vidx], D_p[vidx], K_I[vidx], K_Px[vidx],
                list(input_names), list(state_names), spec, (act_coef, act_tau), (sens_coef, sens_tau),
                tau_max, c_skew, sigma, n_frequencies, gm_w,
            )
            stable_out[vidx] = stable_v

        for pre in ("input", "output", "multiloop_input", "multiloop_output"):
            gl, gh, ph = disk_to_gain_phase(out[f"{pre}_disk_margin"], sigma)
            out[f"{pre}_disk_gm_db"] = np.where(np.isnan(gh), np.nan, 20.0 * np.log10(gh))
            out[f"{pre}_disk_pm_deg"] = ph
        unstable = valid & (stable_out == 0)
        for k in out:
            if not k.endswith("crossover_rad_s"):
                out[k][unstable] = 0.0

    req = spec.requirements
    g, pmr = req.gain_margin_db, req.phase_margin_deg
    # Each requirement tested on whole arrays (``not x >= r``: NaN fails); then the failures are
    # listed in the order point, closed-loop stability, break point (input, output), channel,
    # test (lower and upper gain margin, phase margin).
    tests = []  # (break point, channel names, quantity, value, required, frequency, failed)
    for pre, names in (("input", input_names), ("output", state_names)):
        lo, hi, pm = out[f"{pre}_gm_lower_db"], out[f"{pre}_gm_upper_db"], out[f"{pre}_pm_deg"]
        tests += [(pre, names, "gm_lower_db", lo, -g, gm_w[f"{pre}_gm_lower_db"], ~(lo <= -g)),
                  (pre, names, "gm_upper_db", hi, g, gm_w[f"{pre}_gm_upper_db"], ~(hi >= g)),
                  (pre, names, "pm_deg", pm, pmr, out[f"{pre}_crossover_rad_s"], ~(np.abs(pm) >= pmr))]
    tested = np.zeros(N, bool)
    tested[vidx] = stable_out[vidx] != 0
    unstable_pts = vidx[stable_out[vidx] == 0]
    hits = [(unstable_pts, np.zeros(unstable_pts.size, np.int64), np.full(unstable_pts.size, -1))]
    for t, test in enumerate(tests):
        r, c = np.nonzero(test[-1] & tested[:, None])
        hits.append((r, c, np.full(r.size, t)))
    ri, ci, ki = (np.concatenate(x) for x in zip(*hits))
    order = np.lexsort((np.where(ki < 0, -1, ki % 3), ci, np.where(ki < 0, -1, ki // 3), ri))
    failures: list[MarginFailure] = []
    for r, c, t in zip(ri[order].tolist(), ci[order].tolist(), ki[order].tolist()):
        if t < 0:
            failures.append(MarginFailure(r, "closed_loop", "", "stability", 0.0, 0.0))
        else:
            pre, names, quantity, value, required, at, _ = tests[t]
            failures.append(MarginFailure(r, pre, names[c], quantity, float(value[r, c]), required, float(at[r, c])))
    meets = tested.astype(np.int8)
    meets[ri] = 0

    return MarginResult(**out, stable=stable_out, meets_requirements=meets, failures=failures)


def _compute(out, vidx, Ap, Bp, Cp, Dp, KI, KPx, input_names, state_names, spec, act, sens, tau_max, c_skew, sigma,
             n_frequencies, gm_w=None) -> np.ndarray:
    """Fill ``out[...][vidx]`` for the valid points; returns their stability flags. ``gm_w``
    receives the frequency of each gain margin (0 when set at DC, NaN when infinite)."""
    Nv, n, m, p = Ap.shape[0], Ap.shape[1], Bp.shape[2], Cp.shape[1]
    # controller (x_m, u_a) -> u_c:  e' = C x_m + D u_a,  u_c = -K_I e - K_Px x_m
    Ak, Bk, Ck, Dk = np.zeros((Nv, p, p)), Cp, -KI, -KPx
    act_ss = _block_diag_ss(input_names, spec.actuators)
    sens_ss = _block_diag_ss(state_names, spec.sensors)
    Acl, Bo, Co, Bm, Cm = _closed_loop(Ap, Bp, Dp, Ak, Bk, Ck, Dk, act_ss, sens_ss)
    lam_cl, V_cl = np.linalg.eig(Acl)
    lam_o = np.linalg.eigvals(Acl - Bo @ Co) if tau_max > 0 else None
    stable = (lam_cl.real < -1e-10 * (1.0 + np.abs(lam_cl))).all(axis=1)

    # ---- frequency grid from the point's own poles ------------------------------------------
    lam_ol = [np.linalg.eigvals(Ap), lam_cl]  # (the integrators' poles are at 0)
    for A_blk in (act_ss[0], sens_ss[0]):
        if A_blk.size:
            lam_ol.append(np.broadcast_to(np.linalg.eigvals(A_blk), (Nv, A_blk.shape[0])))
    lam = np.concatenate(lam_ol, axis=1)
    mag = np.abs(lam)
    top = mag.max(axis=1, initial=0.0)
    use = mag > 1e-9 * np.maximum(top, 1e-300)[:, None]
    lo = np.where(use, mag, np.inf).min(axis=1) / 100.0
    hi = np.where(use, mag, 0.0).max(axis=1) * 100.0
    none = ~np.isfinite(lo) | (hi <= 0)
    lo, hi = np.where(none, 1e-3, lo), np.where(none, 1e3, hi)
    t = np.linspace(0.0, 1.0, n_frequencies)
    grid = [np.exp(np.log(lo)[:, None] + t * np.log(hi / lo)[:, None])]
    zeta = np.clip(np.abs(lam.real) / np.maximum(mag, 1e-300), 1e-4, 0.5)
    for f in (1.0, 1.0 - zeta, 1.0 + zeta):
        grid.append(np.where(use, mag * f, lo[:, None]))
    if tau_max > 0:
        n_lin = int(min(2000, math.ceil(float(hi.max()) * tau_max)))
        lin = np.arange(1, n_lin + 1) / tau_max
        grid.append(np.minimum(lin[None, :], hi[:, None]))
    W = np.sort(np.concatenate(grid, axis=1), axis=1)
    F = W.shape[1]

    # ---- coarse frequency responses ---------------------------------------------------------
    s_idx = np.nonzero(stable)[0]
    loop = _Loop(_Lazy(lambda: Resolvent(Ap, Bp, np.broadcast_to(np.eye(n), (Nv, n, n)), np.zeros((Nv, n, m)))),
                 _Lazy(lambda: Resolvent(Ak, Bk, Ck, Dk)), _Lazy(lambda: Resolvent(Ak, Dp, Ck, np.zeros((Nv, m, m)))),
                 act, sens, sigma)
    if tau_max == 0 and MODAL:
        loop.fast = _ClosedLoop(lam_cl, V_cl, Bo, Co, Bm, Cm)
    # the compiled kernel (kernel.py) takes the searches at the points of a good modal form
    kern: Any = None  # (a kernel.Modal where set; the lambdas below run only where it is)
    if loop.fast is not None and _kernel.LIB is not None and _kernel.Modal.supports(lam_cl.shape[1], m, n):
        kern = _kernel.Modal(_kernel.LIB, loop.fast.lam, loop.fast.CV, loop.fast.VB, c_skew)
    Ns = s_idx.size
    diag_I = np.empty((Ns, F, m), complex)
    diag_O = np.empty((Ns, F, n), complex)
    mu_I = np.empty((Ns, F))
    mu_O = np.empty((Ns, F))
    ratio = np.ones((Ns, F), complex)
    flat_idx = np.repeat(s_idx, F)
    flat_w = W[s_idx].ravel()
    dI, dO, muI, muO, rat = (x.reshape(Ns * F, *x.shape[2:]) for x in (diag_I, diag_O, mu_I, mu_O, ratio))
    in_c = np.zeros(Ns, bool) if kern is None else loop.fast.good[s_idx]  # (s_idx space)
    c_parts: Any = None
    if in_c.any():
        pos = np.nonzero(in_c)[0]
        res = kern.coarse(s_idx[pos], W[s_idx[pos]])
        c_parts = res[4]
        if pos.size == Ns:  # every point: the kernel's arrays as they are (no copies)
            diag_I, diag_O, mu_I, mu_O = res[:4]
        else:
            diag_I[pos], diag_O[pos], mu_I[pos], mu_O[pos] = res[:4]
    if loop.fast is not None:
        rest = np.nonzero(~in_c)[0]
        step = max(1, CHUNK // F)
        for start in range(0, rest.size, step):
            pos = rest[start : start + step]
            ids = s_idx[pos]
            SI = loop.fast.grid(0, ids, W[ids], lambda i, w: loop.responses(i, w)[0]).reshape(-1, m, m)
            SO = loop.fast.grid(1, ids, W[ids], lambda i, w: loop.responses(i, w)[1]).reshape(-1, n, n)
            diag_I[pos] = np.diagonal(SI, axis1=1, axis2=2).reshape(pos.size, F, m)
            diag_O[pos] = np.diagonal(SO, axis1=1, axis2=2).reshape(pos.size, F, n)
            mu_I[pos] = mu_upper(SI + c_skew * np.eye(m)).reshape(pos.size, F)
            mu_O[pos] = mu_upper(SO + c_skew * np.eye(n)).reshape(pos.size, F)
    for start in range(0, flat_idx.size if loop.fast is None else 0, CHUNK):
        sl = slice(start, start + CHUNK)
        SI, SO, R = loop.responses(flat_idx[sl], flat_w[sl])
        dI[sl] = np.diagonal(SI, axis1=1, axis2=2)
        dO[sl] = np.diagonal(SO, axis1=1, axis2=2)
        muI[sl] = mu_upper(SI + c_skew * np.eye(m))
        muO[sl] = mu_upper(SO + c_skew * np.eye(n))
        if tau_max > 0:
            # det(I + L_0(s)) = det(sI - A_cl) / det(sI - A_o) for the delay-free loop
            jw = 1j * flat_w[sl, None]
            d0 = np.prod(jw - lam_cl[flat_idx[sl]], axis=1) / np.prod(jw - lam_o[flat_idx[sl]], axis=1)
            rat[sl] = np.linalg.det(R) / d0

    # ---- stability with delays: winding of det(I + L_tau) / det(I + L_0) ---------------------
    if tau_max > 0 and Ns:
        turns = np.round((np.unwrap(np.angle(ratio), axis=1)[:, -1] - np.angle(ratio[:, 0])) / (2 * np.pi))
        ok = turns == 0
        stable[s_idx[~ok]] = False
        keep = ok
        s_idx, diag_I, diag_O, mu_I, mu_O = s_idx[keep], diag_I[keep], diag_O[keep], mu_I[keep], mu_O[keep]
        in_c = in_c[keep]
        Ns = s_idx.size
    if Ns == 0:
        return stable.astype(np.int8)
    Ws = W[s_idx]
    rows = vidx[s_idx]

    # ---- DC loop gains (exact, from the closed loop) -----------------------------------------
    X = np.linalg.solve(Acl[s_idx], np.concatenate([Bo[s_idx], Bm[s_idx]], axis=2))
    SI0 = np.eye(m) - Co[s_idx] @ X[:, :, :m]
    SO0 = np.eye(n) - Cm[s_idx] @ X[:, :, m:]
    s0 = [np.diagonal(SI0, axis1=1, axis2=2), np.diagonal(SO0, axis1=1, axis2=2)]

    def select(kind: np.ndarray, ch: np.ndarray, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Loop-at-a-time S_ii for brackets of kind 0 (input) / 1 (output)."""
        return loop.diagonal(kind, ch, idx, w)

    # ---- loop at a time: crossings ----------------------------------------------------------
    # per kind: log |L|, Im L / |L| (the gain and phase crossing functions), Re L < 0, |S_ii + c|
    parts = []
    for kd, d in enumerate((diag_I, diag_O)):
        if c_parts is not None and in_c.all():
            parts.append(c_parts[kd])
            continue
        parts.append(_crossing_parts(d, c_skew))
        if c_parts is not None:
            for a, b in zip(parts[kd], c_parts[kd]):
                a[in_c] = b
    def f_at(kd: int, phase: int, pt_: np.ndarray, k_: np.ndarray, ch_: np.ndarray) -> np.ndarray:
        """Coarse crossing-function values at samples; the kernel's log |L| is exact only near
        0 dB (kernel.c's crossing_parts): recomputed from the diagonal at its rows."""
        v = parts[kd][phase][pt_, k_, ch_]
        if c_parts is not None and phase == 0:
            sub = np.nonzero(in_c[pt_])[0]
            v[sub] = _crossing_parts((diag_I, diag_O)[kd][pt_[sub], k_[sub], ch_[sub]], c_skew)[0]
        return v

    brackets = []  # (kind, is_phase, pt (in s_idx space), k, ch)
    fvals = []
    for kind in (0, 1):
        for is_phase in (0, 1):
            f, neg = parts[kind][is_phase], parts[kind][2]
            if _kernel.LIB is not None:  # the same scan, compiled
                pt, k, ch = _kernel.sign_changes(_kernel.LIB, f, neg if is_phase else None)
            else:
                fin = np.isfinite(f)
                sc = fin[:, :-1] & fin[:, 1:] & ((f[:, :-1] > 0) != (f[:, 1:] > 0))
                if is_phase:
                    sc &= neg[:, :-1] | neg[:, 1:]
                pt, k, ch = np.nonzero(sc)
            brackets.append(np.stack([np.full(pt.size, kind), np.full(pt.size, is_phase), pt, k, ch], axis=1))
            fvals.append(np.stack([f_at(kind, is_phase, pt, k, ch), f_at(kind, is_phase, pt, k + 1, ch)], axis=1))
    br = np.concatenate(brackets)
    fv = np.concatenate(fvals)
    kind, is_phase, pt, k, ch = br.T
    # Only the phase crossings nearest to |L| = 1 from each side can set a gain margin: drop the
    # others (a delay adds one every pi/tau rad/s, all at tiny |L|). The coarse |L| is within a
    # factor 2 of the crossing's, so keeping everything within a factor 2 of the best is safe.
    if br.shape[0]:
        La = 1.0 / np.where(kind == 0, diag_I[pt, k, np.minimum(ch, m - 1)], diag_O[pt, k, np.minimum(ch, n - 1)]) - 1.0
        Lb = 1.0 / np.where(kind == 0, diag_I[pt, k + 1, np.minimum(ch, m - 1)], diag_O[pt, k + 1, np.minimum(ch, n - 1)]) - 1.0
        amag = np.sqrt(np.abs(La) * np.abs(Lb))
        clean = (is_phase == 1) & (La.real < 0) & (Lb.real < 0)
        key = (kind * Ns + pt) * max(m, n) + ch
        best_lo = np.full(2 * Ns * max(m, n), 0.0)
        best_hi = np.full(2 * Ns * max(m, n), np.inf)
        np.maximum.at(best_lo, key[clean & (amag < 1)], amag[clean & (amag < 1)])
        np.minimum.at(best_hi, key[clean & (amag >= 1)], amag[clean & (amag >= 1)])
        keep = ~clean | ((amag < 1) & (amag >= 0.5 * best_lo[key])) | ((amag >= 1) & (amag <= 2.0 * best_hi[key]))
        br, fv = br[keep], fv[keep]
        kind, is_phase, pt, k, ch = br.T
    logWs = np.log(Ws)
    ta, tb, fa, fb = logWs[pt, k], logWs[pt, k + 1], fv[:, 0], fv[:, 1]

    def crossing_function(kind_, phase_, pt_, ch_, tt):
        L = 1.0 / select(kind_, ch_, s_idx[pt_], np.exp(tt)) - 1.0
        mag = np.abs(L)
        return np.where(phase_ == 1, L.imag / mag, np.log(mag))

    # ---- crossings hidden between two grid points ---------------------------------------------
    # A narrow bump (|L| rising above 1 near a lightly damped mode, the phase touching -180 deg)
    # can start and end between two samples: no sign change shows it. Every sampled local
    # extremum that points towards zero without reaching it is refined; where the refined
    # extremum crosses zero it splits into two brackets.
    jl, jr = _distinct_neighbours(Ws)
    hidden = []
    for kind_ in (0, 1):
        for phase_, limit in ((0, _NEAR_GAIN), (1, _NEAR_PHASE)):
            f = parts[kind_][phase_]
            pt_, k_, ch_, sgn = _near_misses(f, jl, jr, limit, parts[kind_][2] if phase_ else None)
            if pt_.size:
                trip = np.stack([jl[pt_, k_], k_, jr[pt_, k_]], axis=1)
                hidden.append((np.full(pt_.size, kind_), np.full(pt_.size, phase_), pt_, ch_, sgn,
                               logWs[pt_[:, None], trip],
                               sgn[:, None] * f_at(kind_, phase_, np.repeat(pt_, 3), trip.ravel(), np.repeat(ch_, 3)).reshape(-1, 3)))
    if hidden:
        hk, hp, hpt, hch, hs, hx, hf = (np.concatenate(x) for x in zip(*hidden))
        t_ext, v_ext = _split(in_c[hpt], lambda c: kern.peak(hp[c], hk[c], s_idx[hpt[c]], hch[c], hs[c], hx[c], hf[c]),
                              lambda r: peak_refine(lambda sel, tt: hs[r[sel]] * crossing_function(hk[r[sel]], hp[r[sel]], hpt[r[sel]],
                                                                                                   hch[r[sel]], tt),
                                                    np.arange(r.size), hx[r], hf[r]))
        c = np.nonzero(v_ext > 0)[0]
        if c.size:
            both = np.concatenate([c, c])
            kind, is_phase = np.concatenate([kind, hk[both]]), np.concatenate([is_phase, hp[both]])
            pt, ch = np.concatenate([pt, hpt[both]]), np.concatenate([ch, hch[both]])
            fe = hs[c] * v_ext[c]
            ta = np.concatenate([ta, hx[c, 0], t_ext[c]])
            tb = np.concatenate([tb, t_ext[c], hx[c, 2]])
            fa = np.concatenate([fa, hs[c] * hf[c, 0], fe])
            fb = np.concatenate([fb, fe, hs[c] * hf[c, 2]])

    def fcross(sel: np.ndarray, tt: np.ndarray) -> np.ndarray:
        return crossing_function(kind[sel], is_phase[sel], pt[sel], ch[sel], tt)

    troot = _split(in_c[pt], lambda c: (kern.roots(is_phase[c], kind[c], s_idx[pt[c]], ch[c], ta[c], tb[c], fa[c], fb[c]),),
                   lambda r: (illinois(lambda sel, tt: fcross(r[sel], tt), np.arange(r.size), ta[r], tb[r], fa[r], fb[r]),))[0]
    w_root = np.exp(troot)
    L_root = 1.0 / select(kind, ch, s_idx[pt], w_root) - 1.0

    for kd, pre, nch in ((0, "input", m), (1, "output", n)):
        pm = np.full((Ns, nch), np.inf)
        wc = np.full((Ns, nch), np.nan)
        dm = np.full((Ns, nch), np.inf)
        gl = np.full((Ns, nch), -np.inf)
        gu = np.full((Ns, nch), np.inf)
        g = (kind == kd) & (is_phase == 0)
        pmv = np.degrees(np.angle(-L_root[g]))
        # keep, per (pt, ch), the crossover with the smallest |PM|
        order = np.lexsort((np.abs(pmv), ch[g], pt[g]))
        keys = (pt[g] * nch + ch[g])[order]  # sorted: the first of each run is the smallest |PM|
        first = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]]) if keys.size else keys
        best = order[first]
        pm[pt[g][best], ch[g][best]] = pmv[best]
        wc[pt[g][best], ch[g][best]] = w_root[g][best]
        np.minimum.at(dm, (pt[g], ch[g]), np.radians(np.mod(pmv, 360.0)) / w_root[g])
        ph = (kind == kd) & (is_phase == 1)
        Lp = L_root[ph]
        real_neg = (Lp.real < 0) & (np.abs(Lp.imag) <= 1e-6 * np.abs(Lp))
        kg = 1.0 / np.abs(Lp[real_neg])
        pp, cc = pt[ph][real_neg], ch[ph][real_neg]
        below = kg < 1.0
        np.maximum.at(gl, (pp[below], cc[below]), 20.0 * np.log10(kg[below]))
        np.minimum.at(gu, (pp[~below], cc[~below]), 20.0 * np.log10(kg[~below]))
        # the frequency of the crossing that set each gain margin (for the failure messages)
        wl, wu = np.full((Ns, nch), np.nan), np.full((Ns, nch), np.nan)
        dbk, wk = 20.0 * np.log10(kg), w_root[ph][real_neg]
        hit = below & (dbk == gl[pp, cc])
        wl[pp[hit], cc[hit]] = wk[hit]
        hit = ~below & (dbk == gu[pp, cc])
        wu[pp[hit], cc[hit]] = wk[hit]
        # DC: 1 + k L(0) = 0 for real L(0) < 0 (L(0) infinite with integral action)
        s_dc = s0[kd]
        with np.errstate(divide="ignore"):
            L0 = np.where(np.abs(s_dc) > 1e-12, 1.0 / s_dc - 1.0, np.inf).real
        k0 = np.where(np.isfinite(L0) & (L0 < 0), -1.0 / L0, np.nan)
        db0 = 20.0 * np.log10(k0)
        gl = np.where(k0 < 1.0, np.maximum(gl, db0), gl)
        gu = np.where(k0 > 1.0, np.minimum(gu, db0), gu)
        if gm_w is not None:
            gm_w[f"{pre}_gm_lower_db"][rows] = np.where(gl == db0, 0.0, wl)
            gm_w[f"{pre}_gm_upper_db"][rows] = np.where(gu == db0, 0.0, wu)
        for name, val in (("gm_lower_db", gl), ("gm_upper_db", gu), ("pm_deg", pm), ("delay_margin_s", dm), ("crossover_rad_s", wc)):
            out[f"{pre}_{name}"][rows] = val

    # ---- disk margins: refine each coarse peak (parabolic search) -----------------------------
    peaks = [parts[0][3], parts[1][3], mu_I[:, :, None], mu_O[:, :, None]]
    # The highest sample and the next sampled local maxima (at least _PEAK_SHARE of it) are
    # refined (the highest may sit on the flank of a lower peak); the largest refined one counts.
    sel_kind, sel_pt, sel_ch, xs, fs = [], [], [], [], []
    for kd, P in enumerate(peaks):
        C = P.shape[2]
        if _kernel.LIB is not None:  # the same choice, compiled
            top, opt, oj, och = _kernel.peak_select(_kernel.LIB, P, jl, jr, _PEAK_SHARE, _PEAK_OTHERS)
        else:
            P = np.where(np.isfinite(P), P, -np.inf)
            top = np.argmax(P, axis=1)  # (Ns, C)
            pt_, j, ch_ = _local_maxima(P, np.isfinite(P) & (P >= _PEAK_SHARE * P.max(axis=1, keepdims=True)), jl, jr)
            other = np.nonzero(j != top[pt_, ch_])[0]
            # at most _PEAK_OTHERS besides the highest per (point, channel), the highest first (a
            # delay ripples the response into many similar maxima at high frequency)
            other = other[_highest_per_group(pt_[other] * C + ch_[other], P[pt_[other], j[other], ch_[other]], _PEAK_OTHERS)]
            opt, oj, och = pt_[other], j[other], ch_[other]
        pt_ = np.concatenate([np.repeat(np.arange(Ns), C), opt])
        j = np.concatenate([top.ravel(), oj])
        ch_ = np.concatenate([np.tile(np.arange(C), Ns), och])
        jl_, jr_ = jl[pt_, j], jr[pt_, j]
        jj = np.stack([np.maximum(jl_, 0), j, np.minimum(jr_, F - 1)], axis=1)
        sel_kind.append(np.full(pt_.size, kd))
        sel_pt.append(pt_)
        sel_ch.append(ch_)
        xs.append(logWs[pt_[:, None], jj])
        fv_ = P[pt_[:, None], jj, ch_[:, None]]
        fs.append(np.where(np.isfinite(fv_), fv_, -np.inf))
    dk, dpt, dch = np.concatenate(sel_kind), np.concatenate(sel_pt), np.concatenate(sel_ch)
    xs, fs = np.concatenate(xs), np.concatenate(fs)
    edge = (xs[:, 0] >= xs[:, 1]) | (xs[:, 1] >= xs[:, 2])  # peak at a grid end: nothing to refine
    xs[edge], fs[edge] = xs[edge][:, 1:2], fs[edge][:, 1:2]
    eye_m, eye_n = c_skew * np.eye(m), c_skew * np.eye(n)

    def fpeak(sel: np.ndarray, tt: np.ndarray) -> np.ndarray:
        kd_, ch_, idx_, w_ = dk[sel], dch[sel], s_idx[dpt[sel]], np.exp(tt)
        res = np.empty(sel.size)
        lat = np.nonzero(kd_ <= 1)[0]
        if lat.size:
            res[lat] = np.abs(loop.diagonal(kd_[lat], ch_[lat], idx_[lat], w_[lat]) + c_skew)
        for code, eye in ((2, eye_m), (3, eye_n)):
            mk = np.nonzero(kd_ == code)[0]
            if mk.size:
                res[mk] = mu_upper(loop.sensitivity(code - 2, idx_[mk], w_[mk]) + eye)
        return res

    t_pk, v_pk = _split(in_c[dpt], lambda c: kern.peak(np.where(dk[c] <= 1, 2, 3), dk[c] % 2, s_idx[dpt[c]], dch[c], None, xs[c], fs[c]),
                        lambda r: peak_refine(lambda sel, tt: fpeak(r[sel], tt), np.arange(r.size), xs[r], fs[r]))
    # Osborne is the optimal D only for 2 x 2: for more loops search the peak again on the
    # optimized bound itself, warm-starting the D-scaling from the previous evaluation
    def polish_peak(code: int, pts: np.ndarray, t0: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Peak (log w, value) of the optimized bound near ``t0`` (log w) at points ``pts`` (``s_idx`` space):
        in the kernel where it can, else (or where it meets an ill-defined singular pair) in numpy."""
        q = m if code == 2 else n
        if q != 3 or not in_c[pts].any():
            return polish_numpy(code, pts, t0, h)
        t2, v2 = np.empty(pts.size), np.empty(pts.size)
        c = np.nonzero(in_c[pts])[0]
        t2[c], v2[c], redo = kern.polish_peak(code - 2, s_idx[pts[c]], t0[c], h[c], WARM_STEPS)
        r = np.concatenate([np.nonzero(~in_c[pts])[0], c[redo]])
        if r.size:
            t2[r], v2[r] = polish_numpy(code, pts[r], t0[r], h[r])
        return t2, v2

    def polish_numpy(code: int, pts: np.ndarray, t0: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eye = eye_m if code == 2 else eye_n

        def mat(sel: np.ndarray, tt: np.ndarray) -> np.ndarray:
            return loop.sensitivity(code - 2, s_idx[pts[sel]], np.exp(tt)) + eye

        allsel = np.arange(pts.size)
        v0, X = mu_polish(mat(allsel, t0), return_x=True)

        def fopt(sel: np.ndarray, tt: np.ndarray) -> np.ndarray:
            val, X[sel] = mu_polish(mat(sel, tt), iters=WARM_STEPS, x0=X[sel], return_x=True, restart=False)
            return val

        # bracket the peak: walk uphill, doubling the step, until the middle of three is the
        # largest (Osborne's peak, where the search starts, can sit away from the optimized one)
        K = pts.size
        both = fopt(np.concatenate([allsel, allsel]), np.concatenate([t0 - h, t0 + h]))
        x3 = np.stack([t0 - h, t0, t0 + h], axis=1)
        f3 = np.stack([both[:K], v0, both[K:]], axis=1)
        for _ in range(10):
            left = f3[:, 0] > f3[:, 1]
            mv = np.nonzero(left | (f3[:, 2] > f3[:, 1]))[0]
            if not mv.size:
                break
            lf = left[mv][:, None]
            xm, fm = x3[mv], f3[mv]
            tn = np.where(lf[:, 0], xm[:, 0] - 2.0 * (xm[:, 1] - xm[:, 0]), xm[:, 2] + 2.0 * (xm[:, 2] - xm[:, 1]))
            fn = fopt(mv, tn)
            x3[mv] = np.where(lf, np.stack([tn, xm[:, 0], xm[:, 1]], 1), np.stack([xm[:, 1], xm[:, 2], tn], 1))
            f3[mv] = np.where(lf, np.stack([fn, fm[:, 0], fm[:, 1]], 1), np.stack([fm[:, 1], fm[:, 2], fn], 1))
        t2, _ = peak_refine(fopt, allsel, x3, f3, iters=12)
        # converge the D-scaling fully at the peak (the search used a few warm-started steps)
        return t2, mu_polish(mat(allsel, t2), iters=60, x0=X)

    extra = []
    for code, q, osb in ((2, m, mu_I), (3, n, mu_O)):
        mk = np.nonzero(dk == code)[0]
        if q <= 2 or not mk.size:
            continue
        t_mk, v_pk[mk] = polish_peak(code, dpt[mk], t_pk[mk], np.maximum(0.25 * (xs[mk, 2] - xs[mk, 0]), 1e-6))
        # The optimized bound lies below Osborne's everywhere, so a higher peak than the one found
        # can only be where Osborne's coarse samples exceed it: polish those samples (branch and
        # bound). Two peaks of the optimized bound can hide under one of Osborne's, and the higher
        # may lie between samples: search again from the highest polished sample per point that
        # beats the peak found, or comes within _TWIN of it away from the peaks already searched.
        best = np.zeros(Ns)
        np.maximum.at(best, dpt[mk], v_pk[mk])
        sp, sk = np.nonzero(osb > best[:, None])
        if not sp.size:
            continue
        eye = eye_m if code == 2 else eye_n
        bar, near = best[sp] * (1.0 + 1e-9), best[sp] * (1.0 - _TWIN)
        vals = mu_polish(loop.sensitivity(code - 2, s_idx[sp], Ws[sp, sk]) + eye, iters=60, below=near)
        # local maxima of the polished samples (the unpolished ones, under the best peak, left out)
        g = np.full((Ns, F, 1), -np.inf)
        g[sp, sk, 0] = vals
        lp, lk, _ = _local_maxima(g, g > -np.inf, jl, jr)
        pos = np.full((Ns, F), -1)
        pos[sp, sk] = np.arange(sp.size)
        cand = pos[lp, lk]
        cand = cand[vals[cand] > near[cand]]
        pick = vals > bar  # (np.union1d would import numpy.ma: 10 ms at the first call)
        pick[cand] = True
        cand = np.flatnonzero(pick)
        if not cand.size:
            continue
        lo_w = logWs[sp[cand], np.maximum(jl[sp[cand], sk[cand]], 0)]
        hi_w = logWs[sp[cand], np.minimum(jr[sp[cand], sk[cand]], F - 1)]
        searched = _within(dpt[mk], t_mk, sp[cand], lo_w, hi_w)
        cand = cand[(vals[cand] > bar[cand]) | ~searched]
        if not cand.size:
            continue
        best_hit = cand[_highest_per_group(sp[cand], vals[cand], 1)]  # per point, its highest sample
        hp, hk = sp[best_hit], sk[best_hit]
        h2 = np.maximum(0.25 * (logWs[hp, np.minimum(jr[hp, hk], F - 1)] - logWs[hp, np.maximum(jl[hp, hk], 0)]), 1e-6)
        extra.append((np.full(hp.size, code), hp, np.zeros(hp.size, int), polish_peak(code, hp, logWs[hp, hk], h2)[1]))
    if extra:
        dk, dpt, dch, v_pk = (np.concatenate([base, *(e[i] for e in extra)]) for i, base in enumerate((dk, dpt, dch, v_pk)))
    # the supremum may be approached at w -> 0 (exact DC sensitivities) or w -> inf (S -> I,
    # since the plant is strictly proper), where no grid refinement can reach
    peak_mu = [np.zeros(Ns), np.zeros(Ns)]
    for code in (2, 3):
        np.maximum.at(peak_mu[code - 2], dpt[dk == code], v_pk[dk == code])
    # at DC the optimized bound matters only where it could top the peak found (branch and bound)
    ends = [np.abs(s0[0] + c_skew), np.abs(s0[1] + c_skew),
            mu_polish(SI0 + eye_m, below=peak_mu[0])[:, None], mu_polish(SO0 + eye_n, below=peak_mu[1])[:, None]]
    for code in range(4):
        mk = dk == code
        v_pk[mk] = np.maximum(np.maximum(v_pk[mk], ends[code][dpt[mk], dch[mk]]), abs(1.0 + c_skew))
    for code, key, nch in ((0, "input_disk_margin", m), (1, "output_disk_margin", n),
                           (2, "multiloop_input_disk_margin", 1), (3, "multiloop_output_disk_margin", 1)):
        mk = dk == code
        worst = np.zeros((Ns, nch))
        np.maximum.at(worst, (dpt[mk], dch[mk]), v_pk[mk])
        out[key][rows] = 1.0 / (worst if code < 2 else worst[:, 0])
    return stable.astype(np.int8)

"""Reference models (30.12) with unity DC gain (30.13): first order (30.30), second order, none
(servomechanism, Fig. 30.3) and the LQR servo design's ideal closed loop (30.84)–(30.86).
"""

from __future__ import annotations

import numpy as np

from schedgen.design.loops import REFERENCE_TYPES, ReferenceModelSpec
from schedgen.design.systems import servo_system
from schedgen.errors import DesignError

__all__ = ["reference_model"]


def reference_model(
    spec: ReferenceModelSpec,
    n_outputs: int,
    plant: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
    K_servo: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reference model ``(A_ref, B_ref, C_ref, D_ref)`` (30.12), with unity DC gain (30.13).

    Parameters
    ----------
    spec : ReferenceModelSpec
        The configured reference model.
    n_outputs : int
        Number of regulated outputs ``p``.
    plant : tuple of numpy.ndarray, optional
        ``(A_p, B_p, C_p, D_p)`` with any leading dimensions; required for ``lqr_servo``.
    K_servo : numpy.ndarray, optional
        ``(..., m, p + n_p)`` servomechanism gain ``(K_I, K_P^x)``; required for ``lqr_servo``.

    Returns
    -------
    A_ref, B_ref, C_ref, D_ref : numpy.ndarray
        ``(n_ref, n_ref)``, ``(n_ref, p)``, ``(p, n_ref)``, ``(p, p)``; with the plant's leading
        dimensions for ``lqr_servo``.

    Notes
    -----
    ``lqr_servo`` is the ideal closed loop (30.84)–(30.85) of the servomechanism design with
    state ``(e_yI, x_p)``: ``A_ref = A~_s - B~_s K_servo``, ``B_ref = [-I; 0]``,
    ``C_ref = [0, C_p] - D_p K_servo`` (the closed-loop regulated output ``C_p x_p + D_p u``; it
    reduces to ``[0, C_p]`` for ``D_p = 0``), ``D_ref = 0``. In steady state ``d/dt e_yI = 0``
    forces ``y_ref = r``: unity DC gain.
    """
    p = n_outputs
    if spec.type == "first_order":
        inv_tau = 1.0 / np.asarray(spec.time_constants, dtype=float)
        return -np.diag(inv_tau), np.diag(inv_tau), np.eye(p), np.zeros((p, p))
    if spec.type == "second_order":
        A = np.zeros((2 * p, 2 * p))
        B = np.zeros((2 * p, p))
        C = np.zeros((p, 2 * p))
        for i, (w, z) in enumerate(zip(spec.natural_frequency, spec.damping)):
            k = 2 * i
            A[k, k + 1] = 1.0
            A[k + 1, k] = -w * w
            A[k + 1, k + 1] = -2.0 * z * w
            B[k + 1, i] = w * w
            C[i, k] = 1.0
        return A, B, C, np.zeros((p, p))
    if spec.type == "none":
        return np.zeros((0, 0)), np.zeros((0, p)), np.zeros((p, 0)), np.eye(p)
    if spec.type == "lqr_servo":
        if plant is None or K_servo is None:
            raise DesignError("reference_model: type 'lqr_servo' needs plant=(A_p, B_p, C_p, D_p) and K_servo")
        A_p, B_p, C_p, D_p = (np.asarray(a, dtype=float) for a in plant)
        At, Bt = servo_system(A_p, B_p, C_p, D_p)
        n = At.shape[-1]
        A_ref = At - Bt @ K_servo
        B_ref = np.zeros(At.shape[:-2] + (n, p))
        B_ref[..., :p, :] = -np.eye(p)
        C_ref = np.concatenate([np.zeros(C_p.shape[:-1] + (p,)), C_p], axis=-1) - D_p @ K_servo
        return A_ref, B_ref, C_ref, np.zeros(At.shape[:-2] + (p, p))
    raise DesignError(f"reference_model: unknown type {spec.type!r}, expected one of {list(REFERENCE_TYPES)}")

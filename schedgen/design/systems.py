"""The linear systems a loop design is built from (30.11, 30.14–30.21, 30.81).

:func:`cut_plant` selects the loop plant out of the full linearization, :func:`servo_system` adds
the integrated tracking error (the servomechanism of Fig. 30.3), :func:`extended_system` stacks
plant, integrators and reference model. All batched over leading dimensions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from schedgen.errors import DesignError

if TYPE_CHECKING:  # annotations only: design/loops.py parses [design.adaptive], whose math uses this module
    from schedgen.design.loops import DesignLoop

__all__ = ["cut_plant", "servo_system", "extended_system"]


def _check_shape(name: str, a: np.ndarray, tail: tuple[int, ...]) -> None:
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail):] != tail:
        raise DesignError(f"{name}: got shape {a.shape}, expected (..., {', '.join(map(str, tail))})")


def cut_plant(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, model: Any, loop: DesignLoop
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cut the loop plant (30.11) out of the full linear model.

    Parameters
    ----------
    A, B, C, D : numpy.ndarray
        Full linearization about trim, shapes ``(..., nx, nx)``, ``(..., nx, nu)``,
        ``(..., ny, nx)``, ``(..., ny, nu)``; rows of ``C``/``D`` follow ``model.outputs``.
    model : schedgen.models.Model
        Supplies the ``states``, ``inputs`` and ``outputs`` orderings.
    loop : DesignLoop
        The loop whose states, inputs and outputs are selected.

    Returns
    -------
    A_p, B_p, C_p, D_p : numpy.ndarray
        ``(..., n_p, n_p)``, ``(..., n_p, m)``, ``(..., p, n_p)``, ``(..., p, m)``. An output that
        is a model state gets a unit row in ``C_p`` and a zero row in ``D_p``.

    Notes
    -----
    The loop plant is the *incremental* plant about trim (``x_p - x_p_trim``,
    ``u - u_trim``); couplings to states and inputs outside the loop are dropped, which is the
    usual decoupling (e.g. lateral-directional, 30.5–30.6).
    """
    A, B, C, D = (np.asarray(a, dtype=float) for a in (A, B, C, D))
    nx, nu, ny = len(model.states), len(model.inputs), len(model.outputs)
    _check_shape("A", A, (nx, nx))
    _check_shape("B", B, (nx, nu))
    _check_shape("C", C, (ny, nx))
    _check_shape("D", D, (ny, nu))
    si = np.array([model.states.index(s) for s in loop.states])
    ui = np.array([model.inputs.index(u) for u in loop.inputs])
    A_p = A[..., si[:, None], si[None, :]]
    B_p = B[..., si[:, None], ui[None, :]]
    lead = A.shape[:-2]
    p, n_p, m = len(loop.outputs), len(si), len(ui)
    C_p = np.zeros(lead + (p, n_p))
    D_p = np.zeros(lead + (p, m))
    for k, (name, kind) in enumerate(zip(loop.outputs, loop.output_kinds)):
        if kind == "output":
            j = model.outputs.index(name)
            C_p[..., k, :] = C[..., j, si]
            D_p[..., k, :] = D[..., j, ui]
        else:
            C_p[..., k, loop.states.index(name)] = 1.0
    return A_p, B_p, C_p, D_p


def servo_system(A_p: np.ndarray, B_p: np.ndarray, C_p: np.ndarray, D_p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The servomechanism system on ``(e_yI, x_p)`` (Fig. 30.3; 30.19, 30.81), batched.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        Loop plant with common leading dimensions.

    Returns
    -------
    A_s, B_s : numpy.ndarray
        ``A~_s = [[0, C_p], [0, A_p]]`` and ``B~_s = [D_p; B_p]``.
    """
    p, n_p = C_p.shape[-2:]
    lead = A_p.shape[:-2]
    At = np.zeros(lead + (p + n_p, p + n_p))
    At[..., :p, p:] = C_p
    At[..., p:, p:] = A_p
    return At, np.concatenate([D_p, B_p], axis=-2)


def extended_system(
    A_p: np.ndarray,
    B_p: np.ndarray,
    C_p: np.ndarray,
    D_p: np.ndarray,
    A_ref: np.ndarray,
    B_ref: np.ndarray,
    C_ref: np.ndarray,
    D_ref: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The extended open loop (30.14)–(30.21) on ``x~ = (e_yI, x_p, x_ref)``.

    Parameters
    ----------
    A_p, B_p, C_p, D_p : numpy.ndarray
        Loop plant, any common leading dimensions.
    A_ref, B_ref, C_ref, D_ref : numpy.ndarray
        Reference model, broadcastable to the same leading dimensions.

    Returns
    -------
    A_t, B_t, B_r : numpy.ndarray
        ``A~ = [[0, C_p, -C_ref], [0, A_p, 0], [0, 0, A_ref]]``, ``B~ = [D_p; B_p; 0]`` and the
        command input ``B~_r = [-D_ref; 0; B_ref]``, so that ``d/dt x~ = A~ x~ + B~ u + B~_r r``.
    """
    p, n_p = C_p.shape[-2:]
    m = B_p.shape[-1]
    n_ref = np.shape(A_ref)[-1]
    lead = np.broadcast_shapes(A_p.shape[:-2], np.shape(A_ref)[:-2])
    n = p + n_p + n_ref
    A_t = np.zeros(lead + (n, n))
    A_t[..., :p, p : p + n_p] = C_p
    A_t[..., :p, p + n_p :] = -np.asarray(C_ref)
    A_t[..., p : p + n_p, p : p + n_p] = A_p
    A_t[..., p + n_p :, p + n_p :] = A_ref
    B_t = np.zeros(lead + (n, m))
    B_t[..., :p, :] = D_p
    B_t[..., p : p + n_p, :] = B_p
    B_r = np.zeros(lead + (n, p))
    B_r[..., :p, :] = -np.asarray(D_ref)
    B_r[..., p + n_p :, :] = B_ref
    return A_t, B_t, B_r

"""Disk margins and the gain and phase margins they imply (Seiler, Packard & Gahinet, IEEE CSM 2020)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["disk_to_gain_phase", "gain_margin_to_disk"]


def disk_to_gain_phase(alpha: Any, sigma: float = 0.0) -> tuple[Any, Any, Any]:
    """Gain range and phase margin guaranteed by a disk margin.

    Parameters
    ----------
    alpha : float or array_like
        Disk margin (size of the disk), >= 0.
    sigma : float
        Skew.

    Returns
    -------
    gain_low, gain_high : float or ndarray
        The loop tolerates gains in ``(gain_low, gain_high)``:
        ``(2 - alpha (1 - sigma)) / (2 + alpha (1 + sigma))`` and
        ``(2 + alpha (1 - sigma)) / (2 - alpha (1 + sigma))`` (``inf`` when the denominator is <= 0).
    phase_deg : float or ndarray
        The largest phase (deg) of the unit circle inside the disk, where the disk boundary
        meets the unit circle: ``cos(phi) = (1 + g_lo g_hi) / (g_lo + g_hi)``
        (``cos(phi) = g_lo`` when ``g_hi`` is infinite; 180 deg when the circles do not meet).
    """
    a = np.asarray(alpha, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = (2.0 - a * (1.0 - sigma)) / (2.0 + a * (1.0 + sigma))
        den = 2.0 - a * (1.0 + sigma)
        hi = np.where(den > 0, (2.0 + a * (1.0 - sigma)) / den, np.inf)
        cosphi = np.where(np.isinf(hi), lo, (1.0 + lo * hi) / (lo + hi))
        phase = np.degrees(np.arccos(np.clip(cosphi, -1.0, 1.0)))
    nan = np.isnan(a)
    lo, hi, phase = np.where(nan, np.nan, lo), np.where(nan, np.nan, hi), np.where(nan, np.nan, phase)
    if np.ndim(alpha) == 0:
        return float(lo), float(hi), float(phase)
    return lo, hi, phase


def gain_margin_to_disk(gm_db: Any) -> Any:
    """Balanced (``sigma = 0``) disk margin whose gain range is ``[1/g, g]``, ``g = 10^(gm/20)``.

    Parameters
    ----------
    gm_db : float or array_like
        Symmetric gain margin, dB (>= 0).

    Returns
    -------
    float or ndarray
        ``alpha = 2 (g - 1) / (g + 1)`` (e.g. 6 dB -> 0.6646).
    """
    g = 10.0 ** (np.asarray(gm_db, dtype=float) / 20.0)
    with np.errstate(invalid="ignore"):
        alpha = np.where(np.isinf(g), 2.0, 2.0 * (g - 1.0) / (g + 1.0))
    return float(alpha) if np.ndim(gm_db) == 0 else alpha

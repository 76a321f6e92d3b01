"""Margins over the envelope: every designed loop at every designed point (the grid-level stage)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from schedgen.analysis.margins.compute import compute_margins
from schedgen.analysis.margins.results import MarginResult
from schedgen.analysis.margins.spec import MarginsSpec

if TYPE_CHECKING:  # the design stage (and its tuner) uses the margins, not the other way round
    from schedgen.design.grid import LoopDesign

__all__ = ["margins_envelope"]


def margins_envelope(designs: list[LoopDesign], spec: MarginsSpec) -> list[MarginResult]:
    """Stability margins of every designed loop at every designed point.

    Parameters
    ----------
    designs : list of LoopDesign
        Loop designs over the grid (flattened points).
    spec : MarginsSpec
        Requirements, actuators, sensors and delays.

    Returns
    -------
    list of MarginResult
        One per loop, in the order of ``designs``.
    """
    out = []
    for d in designs:
        r = d.result
        out.append(compute_margins(d.A_p, d.B_p, d.C_p, d.D_p, r.K_I, r.K_Px, r.loop_inputs, r.loop_states, spec))
    return out

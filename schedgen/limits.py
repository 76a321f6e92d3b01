"""Work limits: a grid too large to run is refused before any work, with an estimate.

A run's cost grows with the number of grid points (the product of the axis lengths): a
``num = 10_000_000`` typo would start a 50-million-point run that takes days and fills the disk.
:func:`check_grid` refuses a grid of more than ``max_points`` points (default
:data:`DEFAULT_MAX_POINTS`, overridden by ``--max-points``) or one whose results would not fit
in this machine's memory, saying how many points, how long and how much disk and memory it
would take.
"""

from __future__ import annotations

import math
import os
from typing import Any

from schedgen.errors import ConfigError

__all__ = ["DEFAULT_MAX_POINTS", "POINTS_PER_SECOND", "MAX_AXIS_POINTS", "MAX_TABLE_VALUE", "estimate", "check_grid"]

#: Default largest grid a run accepts without ``--max-points`` (~1-3 h on 2 cores for the F-16).
DEFAULT_MAX_POINTS = 1_000_000

#: Largest number of breakpoints of one axis (a ``{start, stop, num}`` beyond it is refused by
#: the config itself: it could not even be allocated).
MAX_AXIS_POINTS = 10_000_000

#: Largest magnitude of a value a schedule serves (gains, reference model, trims, adaptive
#: matrices), in any unit. The config's own bounds keep schedgen's results many orders below
#: (LQR weights <= 1e12, so gains scale like the square root of weight ratios times the plant's
#: scaling); a gain of 1e12 would move a surface by one unit for a 1e-12 error, which is no
#: control law in any unit system. A design beyond it is not designed (with the reason), and a
#: file holding such a value at a designed node is refused by every reader (a tampered file).
MAX_TABLE_VALUE = 1e12

#: Conservative throughput of the whole pipeline per worker (the F-16 runs ~250 points/s per core).
POINTS_PER_SECOND = 100.0


def _size(nbytes: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if nbytes < 1000 or unit == "PB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1000
    return f"{nbytes:.3g} PB"  # pragma: no cover


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def _bytes_per_point(nx: int, nu: int, ny: int, loops: list[Any]) -> int:
    """Stored float64 values per grid point: trim, linear models, every loop's design and margins."""
    n = nx * nx + nx * nu + ny * nx + ny * nu + nx + nu + ny + 4
    for loop in loops:
        m, p, k, r = len(loop.inputs), len(loop.outputs), len(loop.states), len(loop.ref_states)
        s = p + k
        n += m * (p + k + r) + r * r + 2 * r * p + p * p + 2 * (s + r) + s * s + s * p + m * s
        n += k * k + k * m + p * k + p * m + k + m + p + 3
        n += 8 * (m + k) + 16
    return 8 * n + 64  # + strings (reasons, methods)


def estimate(config: Any, workers: int = 1, model: Any = None) -> tuple[int, float, float]:
    """``(points, seconds, bytes)`` a run of ``config`` would take on ``workers`` workers."""
    points = math.prod(len(a) for a in config.axes)
    if model is None:
        nx, nu, ny = 13, 4, 8
    else:
        nx, nu, ny = model.nx, model.nu, model.ny
    seconds = points / (POINTS_PER_SECOND * max(1, workers))
    return points, seconds, float(points) * _bytes_per_point(nx, nu, ny, list(config.design or []))


def _memory() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return math.inf


#: Memory per point of a streamed run (the per-point summary fields it keeps, with their reasons),
#: plus this much per loop.
STREAMED_BYTES_PER_POINT = 96
STREAMED_BYTES_PER_LOOP_POINT = 48


def check_grid(config: Any, max_points: int | None = None, workers: int = 1, model: Any = None,
               streamed: bool = False) -> None:
    """Refuse a grid larger than ``max_points`` (or than memory allows) before any work.

    Parameters
    ----------
    config : Config
    max_points : int, optional
        Largest accepted point count; None means :data:`DEFAULT_MAX_POINTS`. An explicit value is
        the user's override of the count; a grid whose results cannot fit in this machine's memory
        is refused either way (no override makes memory: it would only swap, or die).
    workers : int
        For the time estimate.
    model : Model, optional
        For the size estimate (state, input and output counts).
    streamed : bool
        The run writes each chunk into the file as it finishes (``run`` above its streaming
        threshold): it keeps only the per-point summary fields in memory.

    Raises
    ------
    ConfigError
        With the point count and the time, disk and memory estimates.
    """
    points, seconds, nbytes = estimate(config, workers, model)
    shape = " x ".join(f"{len(a)} {a.name}" for a in config.axes)
    limit = DEFAULT_MAX_POINTS if max_points is None else int(max_points)
    if streamed:
        need_memory = float(points) * (STREAMED_BYTES_PER_POINT + STREAMED_BYTES_PER_LOOP_POINT * len(config.design or []))
    else:
        need_memory = 3.0 * nbytes  # chunk results, the assembled grid and the in-memory HDF5 image
    too_many = points > limit
    too_big = need_memory > _memory()
    if too_many or too_big:
        why = (f"more than the limit of {limit:,} points" if too_many
               else f"more than this machine's memory ({_size(_memory())}) can hold")
        advice = f"use a coarser grid, or pass --max-points {points} to run it anyway" if not too_big \
            else "use a coarser grid (or a machine with more memory)"
        raise ConfigError(
            f"grid: {points:,} points ({shape}) is {why}: it would take about {_duration(seconds)} on "
            f"{workers} worker(s), {_size(nbytes)} on disk and {_size(need_memory)} of memory; {advice}"
        )

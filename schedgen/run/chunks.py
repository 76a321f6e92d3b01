"""Chunks of grid points: the unit of parallel, distributed and resumable work.

The grid is cut into chunks of whole altitude rows of one parameter combination, a fixed number
of points each (independent of how many workers run them). Every stage inside a chunk is serial
and deterministic, so a run gives bit-identical results with any number of workers, on Dask, or
resumed after an interruption.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from schedgen.analysis.margins.grid import margins_envelope
from schedgen.config import Config
from schedgen.design.grid import design_envelope
from schedgen.envelope.linearize import drop_non_finite, linearize
from schedgen.envelope.trim import trim_grid
from schedgen.models import Model
from schedgen.noise import capture_stderr
from schedgen.noise import note as noise_note
from schedgen.schedule.file import EnvelopeData

__all__ = ["CHUNK_POINTS", "STAGES", "Chunk", "ChunkResult", "plan_chunks", "compute_chunk", "assemble_envelope",
           "assemble_points", "messages_note", "region", "placeholders", "fill_light", "LIGHT_FIELDS"]

#: Default number of grid points per chunk: large enough to amortize the batched Newton and the
#: vectorized margins, small enough to balance two or more workers on a 40 x 40 grid.
CHUNK_POINTS = 512

#: Stage names a chunk can run, in order.
STAGES = ("trim", "design", "margins")


@dataclass(frozen=True)
class Chunk:
    """Altitude rows ``rows[0]:rows[1]`` x all airspeeds at one parameter-axis combination.

    Attributes
    ----------
    index : int
        Position in the plan (stable for a given grid and chunk size).
    combo : tuple of int
        Index into each parameter axis (empty for an altitude x airspeed grid).
    rows : tuple of int
        Half-open altitude index range.
    """

    index: int
    combo: tuple[int, ...]
    rows: tuple[int, int]

    def points(self, shape: tuple[int, ...]) -> np.ndarray:
        """Flat (C-order) grid indices of the chunk's points, altitude major."""
        i = np.arange(*self.rows)
        j = np.arange(shape[1])
        ii, jj = np.meshgrid(i, j, indexing="ij")
        idx = (ii.ravel(), jj.ravel(), *[np.full(ii.size, c) for c in self.combo])
        return np.ravel_multi_index(idx, shape)


@dataclass
class ChunkResult:
    """Everything computed for one chunk (flat over its points, in :meth:`Chunk.points` order)."""

    chunk: Chunk
    points: np.ndarray
    env: EnvelopeData
    designs: list[Any]
    margins: list[Any]
    seconds: dict[str, float]
    config_sha256: str
    messages: int = 0  # solver/library lines printed to stderr while computing (suppressed)
    first_message: str = ""


def plan_chunks(config: Config, chunk_points: int = CHUNK_POINTS) -> list[Chunk]:
    """Cut the grid of ``config`` into chunks of about ``chunk_points`` points: whole altitude
    rows, as many chunks as rows of ``ceil(chunk_points / airspeeds)`` need, with the rows shared
    out evenly (chunks differ by at most one row, so workers get even shares)."""
    n_alt, n_spd = config.shape[0], config.shape[1]
    rows = max(1, min(n_alt, math.ceil(chunk_points / n_spd)))
    count = math.ceil(n_alt / rows)
    bounds = [(k * n_alt) // count for k in range(count + 1)]
    chunks = []
    for combo in itertools.product(*[range(len(a)) for a in config.axes[2:]]):
        for i0, i1 in zip(bounds[:-1], bounds[1:]):
            chunks.append(Chunk(len(chunks), tuple(combo), (i0, i1)))
    return chunks


_MODELS: dict[tuple[str, tuple[int, ...]], Model] = {}


def _model(config: Config, combo: tuple[int, ...]) -> Model:
    """The model at a parameter combination, built once per process."""
    key = (config.sha256, combo)
    if key not in _MODELS:
        if len(_MODELS) > 64:
            _MODELS.clear()
        _MODELS[key] = config.model(**{a.name: float(a.values[i]) for a, i in zip(config.axes[2:], combo)})
    return _MODELS[key]


def compute_chunk(config: Config, chunk: Chunk, stages: tuple[str, ...] = STAGES,
                  on_stage: Callable[[float], None] | None = None) -> ChunkResult:
    """Run ``stages`` (trim always; then design, margins) on one chunk.

    What the solvers print to stderr meanwhile is counted into the result (:mod:`schedgen.noise`).
    ``on_stage(fraction)`` is told after each stage how much of the chunk's work is done (by
    typical stage cost), so a run of one chunk still shows progress.
    """
    with capture_stderr() as noise:
        result = _compute_chunk(config, chunk, stages, on_stage or (lambda fraction: None))
    return dataclasses.replace(result, messages=noise.count, first_message=noise.first)


#: Typical share of a chunk's time after each stage (F-16, two loops): what ``on_stage`` reports.
_STAGE_DONE = {"trim": 0.35, "design": 0.7, "margins": 1.0}


def _compute_chunk(config: Config, chunk: Chunk, stages: tuple[str, ...], on_stage: Callable[[float], None]) -> ChunkResult:
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    model = _model(config, chunk.combo)
    seconds["model"] = time.perf_counter() - t0
    alt = config.axes[0].values[chunk.rows[0] : chunk.rows[1]]
    spd = config.axes[1].values
    t0 = time.perf_counter()
    res = trim_grid(model, alt, spd, config.condition, config.trim)
    t1 = time.perf_counter()
    lin = linearize(model, res.x, res.u)
    res, lin = drop_non_finite(res, lin, model)
    t2 = time.perf_counter()
    seconds["trim"], seconds["linearize"] = t1 - t0, t2 - t1
    on_stage(_STAGE_DONE["trim"] if "design" in stages and config.design else 1.0)
    shape = (len(alt), len(spd))
    grid = lambda a: a.reshape(*shape, *a.shape[1:])  # noqa: E731
    env = EnvelopeData(
        axes=[("altitude", alt, config.axes[0].unit), ("airspeed", spd, config.axes[1].unit)],
        states=list(model.states), inputs=list(model.inputs), outputs=list(model.outputs),
        units=dict(model.units), long_names={n: model.long_name(n) for n in model.units},
        x=grid(res.x), u=grid(res.u), y=grid(res.y), feasible=grid(res.feasible),
        reason=grid(np.array(res.reason, dtype=object)), residual=grid(res.residual),
        method=grid(np.array(res.method, dtype=object)), A=grid(lin.A), B=grid(lin.B), C=grid(lin.C), D=grid(lin.D),
        model=config.model_name, config_text=config.text, config_sha256=config.sha256,
    )
    designs: list[Any] = []
    margins: list[Any] = []
    if "design" in stages and config.design:
        t0 = time.perf_counter()
        designs = design_envelope(env, config.design)
        seconds["design"] = time.perf_counter() - t0
        on_stage(_STAGE_DONE["design"] if "margins" in stages else 1.0)
        if "margins" in stages:
            t0 = time.perf_counter()
            margins = margins_envelope(designs, config.margins)
            seconds["margins"] = time.perf_counter() - t0
            on_stage(1.0)
    return ChunkResult(chunk, chunk.points(config.shape), env, designs, margins, seconds, config.sha256)


def messages_note(results: list[ChunkResult]) -> str | None:
    """One line for the solver messages suppressed over all chunks (None if there were none)."""
    first = next((r.first_message for r in results if r.messages), "")
    return noise_note(sum(r.messages for r in results), first)


def _scatter(values: list[np.ndarray], points: list[np.ndarray], n: int) -> np.ndarray:
    first = values[0]
    out = np.empty((n, *first.shape[1:]), dtype=first.dtype)
    if out.dtype.kind == "f":
        out.fill(np.nan)
    for v, p in zip(values, points):
        out[p] = v
    return out


def assemble_envelope(config: Config, results: list[ChunkResult]) -> EnvelopeData:
    """Put the chunks' trims and linear models back on the whole grid."""
    shape, n = config.shape, int(np.prod(config.shape))
    pts = [r.points for r in results]
    first = results[0].env
    k = first.feasible.ndim

    def full(name: str) -> np.ndarray:
        arrays = [getattr(r.env, name) for r in results]
        flat = [a.reshape(-1, *a.shape[k:]) for a in arrays]
        out = _scatter(flat, pts, n)
        return out.reshape(*shape, *out.shape[1:])

    return dataclasses.replace(
        first,
        axes=[(a.name, a.values, a.unit) for a in config.axes],
        **{f: full(f) for f in ("x", "u", "y", "feasible", "reason", "residual", "method", "A", "B", "C", "D")},
    )


def assemble_points(items: list[Any], points: list[np.ndarray], n: int) -> Any:
    """Scatter per-point dataclasses (DesignResult, LoopDesign, MarginResult) onto ``n`` points.

    Array fields with one row per point are scattered; ``reason`` lists likewise; ``failures``
    get their point indices mapped to the global grid; labels are taken from the first item.
    """
    first = items[0]
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(first):
        values = [getattr(it, f.name) for it in items]
        v0 = values[0]
        if f.metadata.get("per_point") is False:  # e.g. an adaptive design's spec and rates
            kwargs[f.name] = v0
        elif dataclasses.is_dataclass(v0):
            kwargs[f.name] = assemble_points(values, points, n)
        elif isinstance(v0, np.ndarray) and v0.ndim >= 1:
            kwargs[f.name] = _scatter(values, points, n)
        elif f.name == "reason":
            merged = [""] * n
            for v, p in zip(values, points):
                for text, k in zip(v, p):
                    merged[int(k)] = text
            kwargs[f.name] = merged
        elif f.name == "failures":
            fails = [dataclasses.replace(x, point=int(p[x.point])) for v, p in zip(values, points) for x in v]
            kwargs[f.name] = sorted(fails, key=lambda x: x.point)
        else:
            kwargs[f.name] = v0
    return type(first)(**kwargs)


# ------------------------------------------------------------------------------------ streaming

#: Per-point fields a streamed run keeps in memory for its summary (the rest goes to the file).
LIGHT_FIELDS = ("feasible", "reason", "residual", "method", "designed", "riccati_residual", "stable", "meets_requirements")


def region(chunk: Chunk) -> tuple[Any, ...]:
    """The chunk's part of the grid as an index into grid-shaped arrays (a hyperslab)."""
    return (slice(*chunk.rows), slice(None), *chunk.combo)


def _fill(dtype: np.dtype) -> Any:
    return np.nan if dtype.kind in "fc" else ("" if dtype.kind in "OUS" else 0)


def placeholders(config: Config, first: ChunkResult) -> tuple[EnvelopeData, list[Any], list[Any]]:
    """Full-grid envelope, designs and margins shaped like ``first``: light fields
    (:data:`LIGHT_FIELDS`) as real arrays to be filled, every other array a memory-free
    broadcast of NaN / 0 / ''."""
    shape, n = config.shape, int(np.prod(config.shape))
    k = first.env.feasible.ndim

    def stand_in(name: str, v: np.ndarray, lead: tuple[int, ...], tail: tuple[int, ...]) -> np.ndarray:
        fill = _fill(v.dtype)
        if name in LIGHT_FIELDS:
            out = np.empty((*lead, *tail), dtype=v.dtype)
            out.fill(fill)
            return out
        return np.broadcast_to(np.array(fill, dtype=v.dtype), (*lead, *tail))

    env = dataclasses.replace(
        first.env,
        axes=[(a.name, a.values, a.unit) for a in config.axes],
        **{f: stand_in(f, getattr(first.env, f), shape, getattr(first.env, f).shape[k:])
           for f in ("x", "u", "y", "feasible", "reason", "residual", "method", "A", "B", "C", "D")},
    )

    def flat(item: Any) -> Any:
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(item):
            v = getattr(item, f.name)
            if f.metadata.get("per_point") is False:  # e.g. an adaptive design's spec and rates
                kwargs[f.name] = v
            elif dataclasses.is_dataclass(v):
                kwargs[f.name] = flat(v)
            elif isinstance(v, np.ndarray) and v.ndim >= 1:
                kwargs[f.name] = stand_in(f.name, v, (n,), v.shape[1:])
            elif f.name == "reason":
                kwargs[f.name] = [""] * n
            elif f.name == "failures":
                kwargs[f.name] = []
            else:
                kwargs[f.name] = v
        return type(item)(**kwargs)

    return env, [flat(d) for d in first.designs], [flat(m) for m in first.margins]


def fill_light(env: EnvelopeData, designs: list[Any], margins: list[Any], r: ChunkResult) -> None:
    """Copy a chunk's light fields into the full-grid stand-ins of :func:`placeholders`; failures
    are appended with global point indices (sort them by point at the end)."""
    idx = region(r.chunk)
    for f in ("feasible", "reason", "residual", "method"):
        getattr(env, f)[idx] = getattr(r.env, f)
    for full, part in zip(designs, r.designs):
        for f in ("designed", "riccati_residual"):
            getattr(full.result, f)[r.points] = getattr(part.result, f)
        for text, k in zip(part.result.reason, r.points):
            full.result.reason[int(k)] = text
    for full, part in zip(margins, r.margins):
        for f in ("stable", "meets_requirements"):
            getattr(full, f)[r.points] = getattr(part, f)
        full.failures.extend(dataclasses.replace(x, point=int(r.points[x.point])) for x in part.failures)

"""The pipeline as Python calls: trim -> linearize -> design -> margins -> schedule file.

Each function here is what one CLI command does, usable from a notebook just the same::

    from schedgen.run import pipeline
    cfg = pipeline.load_config("configs/f16.toml")
    env = pipeline.trim_envelope(cfg)
    pipeline.write_trim(env, "f16.h5")
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from schedgen.analysis.margins.grid import margins_envelope as margins_grid
from schedgen.analysis.margins.results import FIELDS as MARGIN_FIELDS
from schedgen.analysis.margins.results import MarginResult
from schedgen.analysis.margins.spec import MarginsSpec
from schedgen.config import Config, load_config, parse_analysis, parse_config
from schedgen.design import CONTROL_LAW, DesignResult
from schedgen.design.grid import LoopDesign
from schedgen.design.grid import design_envelope as design_grid
from schedgen.design.loops import DesignLoop
from schedgen.envelope.trim import Progress
from schedgen.errors import DesignError, SchedgenError
from schedgen.run.chunks import (
    CHUNK_POINTS,
    STAGES,
    ChunkResult,
    assemble_envelope,
    assemble_points,
    fill_light,
    placeholders,
    plan_chunks,
    region,
)
from schedgen.run.parallel import ChunkStore, default_workers, execute
from schedgen.schedule import file as schedule
from schedgen.schedule.file import (
    EnvelopeData,
    atomic_new_file,
    atomic_update,
    read_envelope,
    write_envelope,
)

__all__ = [
    "StageTiming",
    "LoopDesign",
    "load_config",
    "parse_config",
    "parse_analysis",
    "read_envelope",
    "trim_envelope",
    "write_trim",
    "design_envelope",
    "write_design",
    "margins_envelope",
    "write_margins",
    "read_designs",
    "write_linear_models",
    "RunResult",
    "run",
    "partial_directory",
    "default_workers",
]



@dataclass
class StageTiming:
    """Wall time and point count of one pipeline stage (for the CLI summary)."""

    stage: str
    seconds: float
    points: int
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def rate(self) -> float:
        """Points per second."""
        return self.points / self.seconds if self.seconds > 0 else float("inf")


def trim_envelope(
    config: Config,
    progress: Progress | None = None,
    timings: list[StageTiming] | None = None,
    workers: int = 1,
    chunk_points: int = CHUNK_POINTS,
) -> EnvelopeData:
    """Trim and linearize the model at every grid point of ``config``.

    The grid is solved in chunks of whole altitude rows (:mod:`schedgen.run.chunks`); parameter
    axes beyond altitude and airspeed (e.g. the F-16's ``xcg``) load the model once per value.

    Parameters
    ----------
    config : Config
    progress : callable, optional
        ``progress(done, total)`` over all grid points.
    timings : list, optional
        Receives a :class:`StageTiming` for ``trim`` and ``linearize`` (summed over chunks).
    workers : int
        Local worker processes; the result does not depend on it.
    chunk_points : int
        Points per chunk (continuation runs within a chunk).

    Returns
    -------
    EnvelopeData
    """
    chunks = plan_chunks(config, chunk_points)
    results, _ = execute(config, chunks, ("trim",), workers=workers, progress=progress)
    if timings is not None:
        timings.extend(_chunk_timings(results, ("trim", "linearize")))
    return assemble_envelope(config, results)


def _chunk_timings(results: list[ChunkResult], stages: tuple[str, ...]) -> list[StageTiming]:
    """Per-stage compute time summed over chunks, with the points each stage handled."""
    out = []
    for stage in stages:
        seconds = sum(r.seconds.get(stage, 0.0) for r in results)
        if stage == "trim":
            points = sum(len(r.points) for r in results)
        elif stage == "linearize":
            points = sum(int(r.env.feasible.sum()) for r in results)
        else:
            points = sum(int(d.result.designed.sum()) for r in results for d in r.designs)
        out.append(StageTiming(stage, seconds, points))
    return out


def write_trim(env: EnvelopeData, path: str | Path) -> Path:
    """Write the trim and linear models to a new schedule file (atomically)."""
    path = Path(path)
    with atomic_new_file(path) as f:
        write_envelope(f, env)
    return path


def design_envelope(env: EnvelopeData, loops: list[DesignLoop], timings: list[StageTiming] | None = None) -> list[LoopDesign]:
    """Design every loop at every feasible point of ``env`` (:func:`schedgen.design.design_envelope`).

    Parameters
    ----------
    env : EnvelopeData
        Trimmed and linearized envelope.
    loops : list of DesignLoop
        Validated loop specifications.
    timings : list, optional
        Receives one :class:`StageTiming` ``design`` over all loops.

    Returns
    -------
    list of LoopDesign
        One per loop, in order; arrays flattened over the grid (C order).
    """
    t0 = time.perf_counter()
    out = design_grid(env, loops)
    if timings is not None:
        n = int((np.asarray(env.feasible) != 0).sum())
        timings.append(StageTiming("design", time.perf_counter() - t0, n * len(loops), {"loops": len(loops)}))
    return out


def write_design(path: str | Path, env: EnvelopeData, designs: list[LoopDesign], config_text: str | None = None) -> None:
    """Replace the design groups of an existing schedule file (atomically).

    ``config_text`` (default: the file's own config) is recorded on ``/design``.
    """
    with atomic_update(path) as f:
        schedule.write_design(f, env, designs, CONTROL_LAW, config_text)


def margins_envelope(designs: list[LoopDesign], spec: MarginsSpec, timings: list[StageTiming] | None = None) -> list[MarginResult]:
    """Stability margins of every designed loop at every designed point (:mod:`schedgen.analysis.margins`).

    Parameters
    ----------
    designs : list of LoopDesign
        Loop designs over the grid.
    spec : MarginsSpec
        Requirements, actuators, sensors and delays.
    timings : list, optional
        Receives one :class:`StageTiming` ``margins`` over all loops.

    Returns
    -------
    list of MarginResult
        One per loop, in the order of ``designs``.
    """
    t0 = time.perf_counter()
    out = margins_grid(designs, spec)
    if timings is not None:
        timings.append(StageTiming("margins", time.perf_counter() - t0, sum(int(d.result.designed.sum()) for d in designs),
                                   {"loops": len(designs)}))
    return out


def write_margins(path: str | Path, env: EnvelopeData, designs: list[LoopDesign], results: list[MarginResult],
                  spec: MarginsSpec, config_text: str | None = None) -> None:
    """Replace the margins groups of an existing schedule file (atomically).

    ``config_text`` (default: the file's own config) is recorded on ``/margins``.
    """
    with atomic_update(path) as f:
        schedule.write_margins(f, env, designs, results, spec, MARGIN_FIELDS, config_text)


def read_designs(path: str | Path, env: EnvelopeData, loops: list[DesignLoop]) -> list[LoopDesign]:
    """Recompute nothing: rebuild :class:`LoopDesign` objects from a file's ``/design`` groups.

    The margins stage uses this so that it analyses exactly the gains stored in the file.
    """
    n = env.feasible.size
    stored = schedule.read_design_groups(path, [loop.name for loop in loops])
    out = []
    for loop in loops:
        g = stored[loop.name]
        wanted = {"loop_state": list(loop.states), "loop_input": list(loop.inputs), "loop_output": list(loop.outputs)}
        for dim, names in wanted.items():
            if g[dim] != names:
                raise DesignError(
                    f"margins: /design/{loop.name} was designed with {dim} {g[dim]}, the config says "
                    f"{names}; run 'schedgen design' with this config first"
                )
        get = lambda k: g[k].reshape(n, *g[k].shape[env.feasible.ndim:])  # noqa: E731
        res = DesignResult(
            name=loop.name, K_I=get("K_I"), K_Px=get("K_Px"), K_Pxref=get("K_Pxref"), A_ref=get("A_ref"),
            B_ref=get("B_ref"), C_ref=get("C_ref"), D_ref=get("D_ref"), poles=get("poles_real") + 1j * get("poles_imag"),
            riccati_residual=get("riccati_residual"), designed=get("designed").astype(np.int8),
            reason=list(get("reason")), A_cl=get("A_cl"), B_cl=get("B_cl"), K_servo=get("K_servo"),
            loop_states=loop.states, loop_inputs=loop.inputs, loop_outputs=loop.outputs, ref_states=loop.ref_states,
        )
        out.append(LoopDesign(res, get("A_p"), get("B_p"), get("C_p"), get("D_p"), get("x_trim"), get("u_trim"), get("y_trim")))
    return out


def write_linear_models(
    path: str | Path,
    axes: list[tuple[str, np.ndarray, str]],
    states: list[str],
    inputs: list[str],
    A: np.ndarray,
    B: np.ndarray,
    outputs: list[str] | None = None,
    C: np.ndarray | None = None,
    D: np.ndarray | None = None,
    feasible: np.ndarray | None = None,
    units: dict[str, str] | None = None,
    x_trim: np.ndarray | None = None,
    u_trim: np.ndarray | None = None,
    y_trim: np.ndarray | None = None,
    config_text: str = "",
    model: str = "external",
) -> Path:
    """Write linear models made elsewhere into a schedule file that ``schedgen design`` accepts.

    The design stage reads only ``/trim/feasible`` and ``/linear/*`` (plus trim values, stored
    alongside the gains when given), so any source of linear models can be scheduled.

    Parameters
    ----------
    path : str or Path
        File to write (atomically).
    axes : list of (name, values, unit)
        Grid axes; the first two are altitude and airspeed by convention.
    states, inputs, outputs : list of str
        Labels of the model's states, inputs and outputs (outputs may be empty).
    A, B, C, D : numpy.ndarray
        Linear models, shapes ``(*grid, nx, nx)``, ``(*grid, nx, nu)``, ``(*grid, ny, nx)``,
        ``(*grid, ny, nu)``; NaN at points without a model.
    feasible : numpy.ndarray, optional
        ``(*grid)`` 1/0; default: 1 wherever ``A`` and ``B`` are finite.
    units : dict, optional
        Unit per state/input/output name (default ``"1"``).
    x_trim, u_trim, y_trim : numpy.ndarray, optional
        Trim values, default NaN.
    config_text : str
        Config stored in the file (its ``[[design]]``/``[margins]`` are used by default).
    model : str
        Provenance string for the root ``model`` attribute.

    Returns
    -------
    Path
    """
    import hashlib

    outputs = list(outputs or [])
    A, B = np.asarray(A, float), np.asarray(B, float)
    shape = A.shape[:-2]
    nx, nu, ny = len(states), len(inputs), len(outputs)
    C = np.zeros((*shape, ny, nx)) if C is None else np.asarray(C, float)
    D = np.zeros((*shape, ny, nu)) if D is None else np.asarray(D, float)
    if feasible is None:
        feasible = (np.isfinite(A).all(axis=(-1, -2)) & np.isfinite(B).all(axis=(-1, -2))).astype(np.int8)
    units = {n: (units or {}).get(n, "1") for n in [*states, *inputs, *outputs]}
    nan = lambda k: np.full((*shape, k), np.nan)  # noqa: E731
    env = EnvelopeData(
        axes=[(n, np.asarray(v, float), u) for n, v, u in axes], states=list(states), inputs=list(inputs), outputs=outputs,
        units=units, long_names={}, x=nan(nx) if x_trim is None else np.asarray(x_trim, float),
        u=nan(nu) if u_trim is None else np.asarray(u_trim, float), y=nan(ny) if y_trim is None else np.asarray(y_trim, float),
        feasible=np.asarray(feasible, np.int8), reason=np.where(np.asarray(feasible) == 1, "", "no linear model").astype(object),
        residual=np.zeros(shape), method=np.full(shape, "external", dtype=object), A=A, B=B, C=C, D=D,
        model=model, config_text=config_text, config_sha256=hashlib.sha256(config_text.encode()).hexdigest(),
    )
    return write_trim(env, path)


#: Grids above this many points are streamed into the file by :func:`run` (chunk by chunk).
STREAM_POINTS = 20_000


def _run_streamed(config: Config, path: Path, chunks: list, stages: tuple[str, ...], store: ChunkStore,
                  t_wall: float, **kwargs: object) -> RunResult:
    """:func:`run` with each chunk written into the (temporary) file as soon as it is finished.

    The layout comes from the standard writers applied once to full-grid stand-ins shaped like
    the first chunk; every chunk then fills its hyperslab (:func:`schedgen.schedule.file.write_region`)
    and only the light per-point fields stay in memory. Margin failures are written at the end.
    """
    state: dict[str, object] = {}
    seconds: dict[str, float] = {}
    counts = {"trim": 0, "linearize": 0, "design": 0, "margins": 0}
    with atomic_new_file(path) as f:

        def on_result(r: ChunkResult) -> None:
            if not state:
                env0, des0, mar0 = placeholders(config, r)
                write_envelope(f, env0)
                if des0:
                    schedule.write_design(f, env0, des0, CONTROL_LAW)
                    schedule.write_margins(f, env0, des0, mar0, config.margins, MARGIN_FIELDS)
                schedule.check_region_coverage(f, env0, des0, mar0)
                state.update(env=env0, designs=des0, margins=mar0)
            schedule.write_region(f, region(r.chunk), r.env, r.designs, r.margins)
            fill_light(state["env"], state["designs"], state["margins"], r)  # type: ignore[arg-type]
            for k, v in r.seconds.items():
                seconds[k] = seconds.get(k, 0.0) + v
            counts["trim"] += len(r.points)
            counts["linearize"] += int(r.env.feasible.sum())
            d = sum(int(x.result.designed.sum()) for x in r.designs)
            counts["design"] += d
            counts["margins"] += d

        _, resumed = execute(config, chunks, stages, store=store, on_result=on_result, **kwargs)  # type: ignore[arg-type]
        t_compute = time.perf_counter() - t_wall
        env, designs, margins = state["env"], state["designs"], state["margins"]
        t0 = time.perf_counter()
        for d, m in zip(designs, margins):  # type: ignore[call-overload]
            m.failures.sort(key=lambda x: x.point)
            schedule.write_failures(f["margins"][d.result.name], env, m.failures)
    n = int(np.prod(config.shape))
    timings = [StageTiming(s, seconds.get(s, 0.0), counts[s]) for s in ("trim", "linearize", *(("design", "margins") if designs else ()))]
    timings.append(StageTiming("compute (wall)", t_compute, n))
    timings.append(StageTiming("write", time.perf_counter() - t0, n, {"streamed": True}))
    store.clear()
    return RunResult(env, designs, margins, timings, path, len(chunks), resumed, int(kwargs.get("workers", 1)))  # type: ignore[arg-type]


@dataclass
class RunResult:
    """What :func:`run` produced: the envelope, designs, margins, stage timings and chunk counts."""

    env: EnvelopeData
    designs: list[LoopDesign]
    margins: list[MarginResult]
    timings: list[StageTiming]
    path: Path
    chunks: int = 0
    resumed: int = 0
    workers: int = 1


def partial_directory(path: str | Path) -> Path:
    """Where :func:`run` keeps finished chunks of ``path`` until the file is written."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def run(
    config: Config,
    path: str | Path,
    progress: Progress | None = None,
    workers: int = 1,
    resume: bool = False,
    dask: bool = False,
    scheduler: str | None = None,
    chunk_points: int = CHUNK_POINTS,
    stream: bool | None = None,
) -> RunResult:
    """The whole pipeline: trim -> linearize -> design -> margins, written once, atomically.

    Parameters
    ----------
    config : Config
    path : str or Path
        Schedule file to write.
    progress : callable, optional
        ``progress(done, total)`` over grid points.
    workers : int
        Local worker processes (or the local Dask cluster size); results do not depend on it.
    resume : bool
        Reuse the chunks an interrupted run of the same config left in ``FILE.h5.partial/``.
    dask, scheduler : bool, str, optional
        Distribute the chunks on a local Dask cluster, or on the scheduler at this address.
    chunk_points : int
        Grid points per chunk.
    stream : bool, optional
        Write each chunk into the file as it finishes instead of holding every result until the
        end (default: for grids above :data:`STREAM_POINTS` points). The file is the same either
        way; a streamed :class:`RunResult` holds only the per-point fields the summary needs
        (feasibility, reasons, residuals, designed, stability, requirement flags, failures) and
        memory-free NaN stand-ins for the rest: read the file for those.

    Returns
    -------
    RunResult
    """
    path = Path(path)
    if not (path.parent if str(path.parent) else Path(".")).is_dir():
        raise SchedgenError(f"output: directory '{path.parent}' does not exist")
    stages = STAGES if config.design else ("trim",)
    store = ChunkStore(partial_directory(path), f"{config.sha256}:{','.join(stages)}:{chunk_points}")
    if not resume:
        store.clear()
    t_wall = time.perf_counter()
    chunks = plan_chunks(config, chunk_points)
    n = int(np.prod(config.shape))
    if (n > STREAM_POINTS) if stream is None else stream:
        return _run_streamed(config, path, chunks, stages, store, t_wall, progress=progress, workers=workers,
                             dask=dask, scheduler=scheduler)
    results, resumed = execute(config, chunks, stages, workers=workers, progress=progress, store=store,
                               dask=dask, scheduler=scheduler)
    t_compute = time.perf_counter() - t_wall
    env = assemble_envelope(config, results)
    pts = [r.points for r in results]
    n = env.feasible.size
    designs = [assemble_points([r.designs[k] for r in results], pts, n) for k in range(len(config.design))] if config.design else []
    margins = [assemble_points([r.margins[k] for r in results], pts, n) for k in range(len(config.design))] if config.design else []
    timings = _chunk_timings(results, ("trim", "linearize", *(("design", "margins") if designs else ())))
    timings.append(StageTiming("compute (wall)", t_compute, n))
    t0 = time.perf_counter()
    with atomic_new_file(path) as f:
        write_envelope(f, env)
        if designs:
            schedule.write_design(f, env, designs, CONTROL_LAW)
            schedule.write_margins(f, env, designs, margins, config.margins, MARGIN_FIELDS)
    timings.append(StageTiming("write", time.perf_counter() - t0, n))
    store.clear()
    return RunResult(env, designs, margins, timings, path, len(chunks), resumed, workers)

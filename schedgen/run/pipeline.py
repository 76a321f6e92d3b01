"""The pipeline as Python calls: trim -> linearize -> design -> margins (-> simulate) -> schedule file.

Each function here is what one CLI command does, usable from a notebook just the same::

    from schedgen.run import pipeline
    cfg = pipeline.load_config("configs/f16.toml")
    env = pipeline.trim_envelope(cfg)
    pipeline.write_trim(env, "f16.h5")

:func:`design_envelope` and :func:`margins_envelope` run with BLAS on one thread, as every chunk
of :func:`run` does (:mod:`schedgen.run.parallel`): their matrices are tiny, and the few products
large enough for OpenBLAS to thread (the Lyapunov operators of the design's Newton steps) only
spin the other threads: 1.5x the CPU time and more wall time on two cores.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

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
from schedgen.errors import DesignError, SchedgenError, ScheduleFileError
from schedgen.limits import check_grid, estimate
from schedgen.run.chunks import (
    CHUNK_POINTS,
    STAGES,
    ChunkResult,
    assemble_envelope,
    assemble_points,
    fill_light,
    messages_note,
    placeholders,
    plan_chunks,
    region,
)
from schedgen.run.parallel import ChunkStore, default_workers, execute, work_tag
from schedgen.safe_io import atomic_path, check_output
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
    "check_design_names",
    "write_design",
    "margins_envelope",
    "write_margins",
    "read_designs",
    "simulate_envelope",
    "write_simulation",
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
    max_points: int | None = None,
    notes: list[str] | None = None,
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
    max_points : int, optional
        Largest grid accepted (:func:`schedgen.limits.check_grid`; default its limit).
    notes : list, optional
        Receives one-line notes (suppressed solver messages).

    Returns
    -------
    EnvelopeData
    """
    check_grid(config, max_points, workers)
    chunks = plan_chunks(config, chunk_points)
    results, _ = execute(config, chunks, ("trim",), workers=workers, progress=progress)
    if notes is not None and messages_note(results):
        notes.append(str(messages_note(results)))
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


def write_trim(env: EnvelopeData, path: str | Path, inputs: list[Path] | tuple[()] = ()) -> Path:
    """Write the trim and linear models to a new schedule file (atomically; never over one of ``inputs``)."""
    path = Path(path)
    with atomic_new_file(path, inputs) as f:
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
    with threadpool_limits(limits=1, user_api="blas"):  # as the pipeline's chunks run (module note)
        out = design_grid(env, loops)
    if timings is not None:
        n = int((np.asarray(env.feasible) != 0).sum())
        timings.append(StageTiming("design", time.perf_counter() - t0, n * len(loops), {"loops": len(loops)}))
    return out


def check_design_names(path: str | Path, loops: list[DesignLoop]) -> None:
    """Refuse, before any work, loops whose names clash with the file's loops up to case or
    '-'/'_' (:func:`schedgen.schedule.file.check_loop_names`; :func:`write_design` checks again).

    Parameters
    ----------
    path : str or Path
        The schedule file the loops will be designed into.
    loops : list of DesignLoop
        The config's ``[[design]]`` loops.
    """
    import h5py

    try:
        with h5py.File(path, "r") as f:
            schedule.check_loop_names(f, [loop.name for loop in loops])
    except OSError as exc:
        raise ScheduleFileError(f"schedule: '{path}' cannot be read (truncated or damaged?): {exc}") from exc


def write_design(path: str | Path, env: EnvelopeData, designs: list[LoopDesign], config_text: str | None = None) -> list[str]:
    """Replace the design groups of these loops in an existing schedule file (atomically).

    ``config_text`` (default: the file's own config) is recorded on ``/design`` and on each loop.
    Other loops are kept; margins of the replaced loops are removed. Returns the notes saying so.
    """
    with atomic_update(path) as f:
        return schedule.write_design(f, env, designs, CONTROL_LAW, config_text)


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
    with threadpool_limits(limits=1, user_api="blas"):  # as the pipeline's chunks run (module note)
        out = margins_grid(designs, spec)
    if timings is not None:
        timings.append(StageTiming("margins", time.perf_counter() - t0, sum(int(d.result.designed.sum()) for d in designs),
                                   {"loops": len(designs)}))
    return out


def write_margins(path: str | Path, env: EnvelopeData, designs: list[LoopDesign], results: list[MarginResult],
                  spec: MarginsSpec, config_text: str | None = None) -> list[str]:
    """Replace the margins groups of these loops in an existing schedule file (atomically).

    ``config_text`` (default: the file's own config) is recorded on ``/margins``. Margins of other
    loops are kept only if still valid (same [margins] section, same design). Returns the notes of
    what was removed.
    """
    with atomic_update(path) as f:
        return schedule.write_margins(f, env, designs, results, spec, MARGIN_FIELDS, config_text)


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
        Trim values ``(*grid, nx)``, ``(*grid, nu)``, ``(*grid, ny)``. Default: zero at every
        point with a model (the models are then in deviation coordinates and so is the law
        ``u = u_trim - K ...``), NaN elsewhere. Given values must be finite wherever ``feasible``.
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
    ok = np.asarray(feasible) == 1

    def trim_values(given: np.ndarray | None, k: int, what: str) -> np.ndarray:
        # zero (deviation coordinates) where a model exists, NaN where none: lookup, export-c and
        # check read the trim values of every designed node and reject NaN there
        if given is None:
            return np.where(ok[..., None], 0.0, np.nan) * np.ones((*shape, k))
        arr = np.asarray(given, float)
        if arr.shape != (*shape, k):
            raise SchedgenError(f"write_linear_models: {what} has shape {arr.shape}, expected {(*shape, k)}")
        if not np.isfinite(arr[ok]).all():
            raise SchedgenError(f"write_linear_models: {what} is not finite at a point with a model; "
                                "give finite trim values there, or leave it out (zeros: deviation coordinates)")
        return arr

    env = EnvelopeData(
        axes=[(n, np.asarray(v, float), u) for n, v, u in axes], states=list(states), inputs=list(inputs), outputs=outputs,
        units=units, long_names={}, x=trim_values(x_trim, nx, "x_trim"), u=trim_values(u_trim, nu, "u_trim"),
        y=trim_values(y_trim, ny, "y_trim"),
        feasible=np.asarray(feasible, np.int8), reason=np.where(np.asarray(feasible) == 1, "", "no linear model").astype(object),
        residual=np.zeros(shape), method=np.full(shape, "external", dtype=object), A=A, B=B, C=C, D=D,
        model=model, config_text=config_text, config_sha256=hashlib.sha256(config_text.encode()).hexdigest(),
    )
    return write_trim(env, path)


def simulate_envelope(config: Config, env: EnvelopeData, schedule: Any, scenarios: list[Any] | None = None,
                      histories: list[Any] | None = None, timings: list[StageTiming] | None = None,
                      progress: Any = None) -> list[Any]:
    """Fly the ``[[simulate]]`` scenarios (:func:`schedgen.analysis.simulate.simulate_envelope`).

    Parameters
    ----------
    config : Config
        The schedule's configuration (model, condition, trim settings, actuators, rate limits).
    env : EnvelopeData
    schedule : Schedule
        Open schedule (a file's, or :func:`schedgen.schedule.lookup.schedule_from_design`).
    scenarios : list of Scenario, optional
        Default ``config.simulate``.
    histories : list, optional
        Extra history points for every scenario.
    timings : list, optional
        Receives one :class:`StageTiming` ``simulate`` (points flown over all scenarios).
    progress : callable, optional
        ``progress(scenario_name, samples_done, samples_total)``.

    Returns
    -------
    list of ScenarioResult
    """
    from schedgen.analysis.simulate import simulate_envelope as fly_all

    t0 = time.perf_counter()
    # a flight that diverges (absurd command, uncertainty or adaptation rate) overflows numpy on
    # every sample: it stops with its reason (state not finite), the warnings would flood stderr
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        out = fly_all(config, env, schedule, scenarios, histories, progress=progress)
    if timings is not None:
        timings.append(StageTiming("simulate", time.perf_counter() - t0, sum(int(r.metrics["flown"].sum()) for r in out),
                                   {"scenarios": len(out)}))
    return out


def write_simulation(path: str | Path, results: list[Any], config_text: str, keep_others: bool = False,
                     flown_designs: dict[str, str] | None = None) -> None:
    """Replace ``/simulation`` of an existing schedule file (atomically); with ``keep_others`` only
    the scenarios in ``results`` are replaced. ``flown_designs`` (:func:`schedgen.schedule.file.design_ids`
    of the file the flights used): refused when the file's designs are no longer those."""
    from schedgen.analysis.simulate import METRICS
    from schedgen.errors import ScheduleFileError
    from schedgen.schedule.controller import ANTI_WINDUP

    with atomic_update(path) as f:
        if flown_designs is not None and schedule.design_ids(f) != flown_designs:
            raise ScheduleFileError(f"simulate: the designs of '{path}' were replaced by another command while the flights "
                                    "ran; run 'schedgen simulate' again (the file is unchanged)")
        schedule.write_simulation(f, results, METRICS, config_text, ANTI_WINDUP, keep_others)


#: Grids above this many points are streamed into the file by :func:`run` (chunk by chunk).
STREAM_POINTS = 20_000


def _check_disk(config: Config, path: Path, workers: int) -> None:
    """A streamed file is too large to build in memory (as every other writer does): it is written
    to a temporary file beside the target and renamed on success. The HDF5 library crashes on a
    full disk, so the free space is checked against the size estimate, with a margin, before any
    work (before the chunks are even planned: a 1e14-point plan alone fills memory)."""
    import shutil

    need = 1.5 * estimate(config, workers)[2]
    free = shutil.disk_usage(path.parent if str(path.parent) else ".").free
    if free < need:
        raise SchedgenError(f"run: '{path.parent}' has {free / 1e9:.2f} GB free; the streamed file needs about "
                            f"{need / 1.5e9:.2f} GB (checked with a 1.5x margin before any work)")


def _run_streamed(config: Config, path: Path, chunks: list, stages: tuple[str, ...], store: ChunkStore,
                  t_wall: float, **kwargs: object) -> RunResult:
    """:func:`run` with each chunk written into the (temporary) file as soon as it is finished.

    The layout comes from the standard writers applied once to full-grid stand-ins shaped like
    the first chunk; every chunk then fills its hyperslab (:func:`schedgen.schedule.file.write_region`)
    and only the light per-point fields stay in memory. Margin failures are written at the end.
    """
    import h5py

    state: dict[str, object] = {}
    seconds: dict[str, float] = {}
    results: list[ChunkResult] = []  # light copies for the solver-message note only
    counts = {"trim": 0, "linearize": 0, "design": 0, "margins": 0}
    _check_disk(config, path, int(kwargs.get("workers", 1)))  # type: ignore[call-overload]  (again: time has passed)
    with atomic_path(path, (), "run") as tmp, h5py.File(tmp, "w") as f:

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
            if r.messages:  # only the count and the first message: the chunk itself is not kept
                results.append(SimpleNamespace(messages=r.messages, first_message=r.first_message))  # type: ignore[arg-type]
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
        schedule.refresh_design_ids(f)  # digests of the filled regions, not of the layout's stand-ins
    n = int(np.prod(config.shape))
    timings = [StageTiming(s, seconds.get(s, 0.0), counts[s]) for s in ("trim", "linearize", *(("design", "margins") if designs else ()))]
    timings.append(StageTiming("compute (wall)", t_compute, n))
    timings.append(StageTiming("write", time.perf_counter() - t0, n, {"streamed": True}))
    store.clear()
    notes = store.notes() + [m for m in [messages_note(results)] if m]
    if designs and config.simulate:
        notes.append(f"note: the {len(config.simulate)} [[simulate]] scenario(s) are not flown in a streamed run "
                     f"(grid above {STREAM_POINTS} points); run 'schedgen simulate {path}'")
    return RunResult(env, designs, margins, timings, path, [], len(chunks), resumed,  # type: ignore[arg-type]
                     int(kwargs.get("workers", 1)), notes)  # type: ignore[call-overload]


@dataclass
class RunResult:
    """What :func:`run` produced: the envelope, designs, margins, stage timings and chunk counts."""

    env: EnvelopeData
    designs: list[LoopDesign]
    margins: list[MarginResult]
    timings: list[StageTiming]
    path: Path
    simulations: list[Any] = field(default_factory=list)
    chunks: int = 0
    resumed: int = 0
    workers: int = 1
    notes: list[str] = field(default_factory=list)


def partial_directory(path: str | Path) -> Path:
    """Where :func:`run` keeps finished chunks of ``path`` until the file is written."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


@contextlib.contextmanager
def _resumed_chunks_guard(store: ChunkStore, active: bool) -> Iterator[None]:
    """With chunk files to resume (``active``): results that do not fit together or that no reader
    accepts are one error line, not an internal error or a file every reader refuses. A chunk file
    with the right tag and digest can still be one another program wrote (the digest is no
    signature); this run's own chunks always fit."""
    try:
        yield
    except (ValueError, IndexError, KeyError, TypeError, AttributeError, ScheduleFileError) as exc:
        if not active:
            raise
        raise SchedgenError(f"run: the chunk files resumed from '{store.directory}' do not give a valid schedule "
                            f"({type(exc).__name__}: {' '.join(str(exc).split())[:300]}); they were not written by this "
                            "schedgen run: run again without --resume (nothing was written)") from None


def run(
    config: Config,
    path: str | Path,
    progress: Progress | None = None,
    workers: int = 1,
    resume: bool = False,
    dask: bool = False,
    scheduler: str | None = None,
    chunk_points: int = CHUNK_POINTS,
    max_points: int | None = None,
    simulate: bool = True,
    simulate_progress: Any = None,
    stream: bool | None = None,
) -> RunResult:
    """The whole pipeline: trim -> linearize -> design -> margins (-> simulate), written once, atomically.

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
    max_points : int, optional
        Largest grid accepted (:func:`schedgen.limits.check_grid`; default its limit).
    simulate : bool
        Fly the config's ``[[simulate]]`` scenarios (when it has any) before writing.
    simulate_progress : callable, optional
        ``simulate_progress(scenario_name, samples_done, samples_total)``.
    stream : bool, optional
        Write each chunk into the file as it finishes instead of holding every result until the
        end (default: for grids above :data:`STREAM_POINTS` points). The file is the same either
        way; a streamed :class:`RunResult` holds only the per-point fields the summary needs
        (feasibility, reasons, residuals, designed, stability, requirement flags, failures) and
        memory-free NaN stand-ins for the rest: read the file for those.

    Returns
    -------
    RunResult
        ``notes`` holds one-line notes: damaged or stale chunk files recomputed, suppressed
        solver messages.
    """
    for name, value in (("workers", workers), ("chunk_points", chunk_points)):  # the CLI checks its options; the API here
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise SchedgenError(f"run: {name} = {value!r}, expected an integer >= 1")
    check_output(path)  # before any work: not a directory/device, not read-only, directory writable
    path = Path(path)
    streamed = (int(np.prod(config.shape)) > STREAM_POINTS) if stream is None else bool(stream)
    check_grid(config, max_points, workers, streamed=streamed)
    if streamed:
        _check_disk(config, path, workers)
    stages = STAGES if config.design else ("trim",)
    # a chunk file is bounded by what its points can hold: 64 x the estimate (tuning and adaptive
    # data, reasons and models larger than the estimate's F-16 sizes stay well inside)
    points, _, nbytes = estimate(config)
    store = ChunkStore(partial_directory(path), work_tag(config, stages, chunk_points), 64.0 * nbytes / max(points, 1))
    if not resume:
        store.clear()
    store.check_writable()  # before any work: a read-only or blocked resume store fails now, not after a chunk
    with _resumed_chunks_guard(store, resume and store.count() > 0):
        t_wall = time.perf_counter()
        chunks = plan_chunks(config, chunk_points)
        if streamed:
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
        simulations: list[Any] = []
        flight_error: SchedgenError | None = None
        if designs and config.simulate and simulate:
            from schedgen.schedule.lookup import schedule_from_design

            try:
                simulations = simulate_envelope(config, env, schedule_from_design(env, designs, CONTROL_LAW),
                                                timings=timings, progress=simulate_progress)
            except SchedgenError as exc:  # found after the whole design: keep the schedule, then report it
                flight_error = exc
        t0 = time.perf_counter()
        with atomic_new_file(path) as f:
            write_envelope(f, env)
            if designs:
                schedule.write_design(f, env, designs, CONTROL_LAW)
                schedule.write_margins(f, env, designs, margins, config.margins, MARGIN_FIELDS)
            if simulations:
                from schedgen.analysis.simulate import METRICS
                from schedgen.schedule.controller import ANTI_WINDUP

                schedule.write_simulation(f, simulations, METRICS, config.text, ANTI_WINDUP)
            if resumed:  # chunk files are data anyone can write (their digest is no signature): check the result
                from schedgen.schedule.validate import validate_schedule

                validate_schedule(f, path)
        timings.append(StageTiming("write", time.perf_counter() - t0, n))
        store.clear()
        if flight_error is not None:
            raise type(flight_error)(f"{flight_error}; the schedule (without /simulation) was written to '{path}': "
                                     f"fly it with 'schedgen simulate {path}' once the cause is fixed") from None
        notes = store.notes() + [m for m in [messages_note(results)] if m]
        return RunResult(env, designs, margins, timings, path, simulations, len(chunks), resumed, workers, notes)

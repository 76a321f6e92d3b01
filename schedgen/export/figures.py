"""Figure plumbing shared by the plot modules: matplotlib on demand, checked atomic PNG writes."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from schedgen.errors import SchedgenError
from schedgen.safe_io import atomic_path, check_output

__all__ = ["matplotlib_classes", "save_figure", "make_directory", "plain_text", "render_all"]

F = TypeVar("F", bound=Callable[..., Any])


def plain_text(fn: F) -> F:
    """Draw with matplotlib's mathtext off: names and units come from the file (a user model's, or
    a tampered file's), and a '$' in one ('$x^$') made matplotlib raise while rendering."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            import matplotlib
        except ImportError:  # fn reports the missing extra in one line (matplotlib_classes)
            return fn(*args, **kwargs)
        with matplotlib.rc_context({"text.parse_math": False}):
            return fn(*args, **kwargs)
    return wrapper  # type: ignore[return-value]


def matplotlib_classes() -> tuple[Any, Any]:
    """``(Figure, FigureCanvasAgg)``, or a one-line error naming the extra to install."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise SchedgenError("plot: matplotlib is not installed; pip install schedgen[plot]") from None
    return Figure, FigureCanvasAgg


def save_figure(fig: Any, path: Path, dpi: int = 110) -> Path:
    """Render ``fig`` to ``path`` (PNG) atomically: a temporary file beside it, then a rename.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : Path
        PNG file to write.
    dpi : int
        Resolution.

    Returns
    -------
    Path
    """
    _, Canvas = matplotlib_classes()
    Canvas(fig)
    path = Path(path)
    check_output(path, (), "plot")  # not a directory, device or read-only file (mode bits: also for root)
    with atomic_path(path, (), "plot") as tmp:  # never a 0-byte or half-written PNG; umask/mode kept
        fig.savefig(tmp, format="png", dpi=dpi)
    return path


def make_directory(out: Path) -> None:
    """Create the output directory ``out`` (its parent must exist, as for every output: a typo
    in a path must not create a tree of directories), or a one-line error."""
    parent = out.parent if str(out.parent) else Path(".")
    if os.path.lexists(out) and not out.is_dir():
        raise SchedgenError(f"plot: output '{out}' exists and is not a directory; expected a directory for the PNG files")
    if not out.is_dir() and not parent.is_dir():
        raise SchedgenError(f"plot: directory '{parent}' does not exist (the output directory '{out}' is created "
                            "in an existing one)")
    try:
        out.mkdir(exist_ok=True)
    except OSError as exc:
        raise SchedgenError(f"plot: cannot create '{out}': {exc.strerror or exc}") from None


# Figure jobs of the running render_all (forked workers inherit the list: closures need no pickling).
_JOBS: list[Callable[[], Any]] = []


def _run_job(i: int) -> Any:
    return _JOBS[i]()


def render_all(jobs: Sequence[Callable[[], Any]], workers: int | None = None) -> list[Any]:
    """Call every figure job and return their results in order, on several cores when there are any.

    Matplotlib draws a figure on one core (a 30-panel map takes about a second), and the figures of
    a schedule do not depend on each other: with more than one job and more than one core they
    are drawn by forked worker processes, which inherit the data already read and the matplotlib
    settings in force. Each job writes its own file atomically, so the files are the same either
    way. Serial where ``fork`` is unavailable or other threads are running (forking them is unsafe).

    Parameters
    ----------
    jobs : sequence of callable
        Zero-argument callables (each draws and saves its figures).
    workers : int, optional
        Largest number of processes (default: the cores this process may use).

    Returns
    -------
    list
        ``job()`` of every job, in order.
    """
    import multiprocessing
    import os
    import threading

    cores = workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
    n = min(cores, len(jobs))
    if n < 2 or "fork" not in multiprocessing.get_all_start_methods() or threading.active_count() > 1:
        return [job() for job in jobs]
    from concurrent.futures import ProcessPoolExecutor

    global _JOBS
    _JOBS = list(jobs)
    try:
        with ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("fork")) as pool:
            return list(pool.map(_run_job, range(len(jobs))))
    finally:
        _JOBS = []

"""Figure plumbing shared by the plot modules: matplotlib on demand, checked atomic PNG writes."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from schedgen.errors import SchedgenError
from schedgen.safe_io import atomic_path, check_output

__all__ = ["matplotlib_classes", "save_figure", "make_directory", "plain_text"]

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
    """Create the output directory ``out`` (and parents), or a one-line error."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SchedgenError(f"plot: cannot create '{out}': {exc.strerror or exc}") from None

"""Figure plumbing shared by the plot modules: matplotlib on demand, checked atomic PNG writes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from schedgen.errors import SchedgenError
from schedgen.safe_io import atomic_path, check_output

__all__ = ["matplotlib_classes", "save_figure", "make_directory"]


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

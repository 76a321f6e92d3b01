"""Time the consumers of a finished schedule: plots, point plots, the HTML report, init.

    python bench/report_speed.py          # F-16, configs/f16.toml (9 x 16 grid, two loops)

Prints wall seconds per step (matplotlib rendering dominates; one core).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from schedgen.cli.init import starter_config
from schedgen.export.plot import plot_point, plot_schedule
from schedgen.export.report import write_report
from schedgen.run import pipeline

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        path = d / "f16.h5"
        pipeline.run(pipeline.load_config(ROOT / "configs" / "f16.toml"), path)
        point = {"altitude": 10000.0, "airspeed": 500.0}
        steps = [
            ("plot_schedule (envelope, gains, margins; 2 loops)", lambda: plot_schedule(path, d / "p")),
            ("plot_point (Bode, Nichols, step; 2 loops)", lambda: plot_point(path, d / "q", point)),
            ("write_report with --at (2 loops)", lambda: write_report(path, d / "r.html", at=point)),
            ("starter_config('f16') (trim survey)", lambda: starter_config("f16", d)),
            ("starter_config(example user model)", lambda: starter_config(str(ROOT / "configs" / "example_user_model.py") + ":build", d)),
        ]
        for label, fn in steps:
            t0 = time.perf_counter()
            fn()
            print(f"{label:<55} {time.perf_counter() - t0:7.2f} s")


if __name__ == "__main__":
    main()

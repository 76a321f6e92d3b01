"""Benchmark configs: ``configs/f16.toml`` with another grid and without per-point tuning.

The speed targets (issue 14) are for the pipeline trim -> linearize -> design -> margins with the
config's fixed weights; ``[design.tune]`` (bench/tune_speed.py) and ``[[simulate]]``
(bench/simulate_speed.py) have their own benches.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
F16 = ROOT / "configs" / "f16.toml"


def without_tuning(text: str) -> str:
    """``text`` with every ``[design.tune]`` table removed (up to the next table header)."""
    return re.sub(r"^\[design\.tune\]\n.*?(?=^\[)", "", text, flags=re.S | re.M)


def without_simulate(text: str) -> str:
    """``text`` without its ``[[simulate]]`` scenarios (in configs/f16.toml they close the file)."""
    return re.sub(r"^(# [^\n]*\n)*\[\[simulate\]\].*\Z", "", text, count=1, flags=re.S | re.M)


def f16_grid(n_altitude: int, n_airspeed: int | None = None, airspeed: tuple[float, float] = (150.0, 900.0),
             altitude: tuple[float, float] = (0.0, 40000.0), tune: bool = False, simulate: bool = False) -> str:
    """``configs/f16.toml`` on an altitude x airspeed grid (``altitude`` ft, ``airspeed`` ft/s).

    Without ``tune`` its ``[design.tune]`` tables are removed, without ``simulate`` its
    ``[[simulate]]`` scenarios (they need a grid that holds their points).

    A 1-point grid is the pair of range starts.
    """
    n_airspeed = n_altitude if n_airspeed is None else n_airspeed

    def axis(span: tuple[float, float], num: int) -> str:  # one point: a list (num = 1 keeps only start)
        return f"[{span[0]}]" if num == 1 else f"{{ start = {span[0]}, stop = {span[1]}, num = {num} }}"

    grid = f"[grid]\naltitude = {axis(altitude, n_altitude)}     # ft\nairspeed = {axis(airspeed, n_airspeed)}     # ft/s\n\n"
    text, count = re.subn(r"^\[grid\]\n.*?(?=^\[)", grid, F16.read_text(), count=1, flags=re.S | re.M)
    if count != 1:
        raise SystemExit(f"{F16}: no [grid] section to replace")
    text = text if tune else without_tuning(text)
    return text if simulate else without_simulate(text)

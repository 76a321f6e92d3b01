"""Streamed runs (each chunk written into the file as it finishes) give the same file.

Oracle: the non-streamed run of the same config, which assembles every chunk in memory and
writes each dataset whole. Every dataset and attribute (except creation times) must be equal
to the bit, on a grid with an extra parameter axis, infeasible points and margin failures.
"""

import h5py
import numpy as np
import re

import pytest
from conftest import ADAPTIVE_SECTION, DESIGN_LOOPS, DESIGN_SECTIONS, MARGINS_SECTION, ROOT

from schedgen.run import pipeline

CONFIG = """
[model]
name = "f16"
[grid]
altitude = { start = 0.0, stop = 40000.0, num = 3 }
airspeed = { start = 150.0, stop = 900.0, num = 4 }
xcg = [0.3, 0.38]
"""
SECTIONS = DESIGN_SECTIONS.replace("phase_margin_deg = 45.0", "phase_margin_deg = 60.0")  # some points fail
# The last loop with an adaptive table (conftest), and the bundled config with [design.tune] too: a streamed
# run (over 20,000 points) of either once failed after its first chunk (the adaptive spec was
# rebuilt from its derived fields; the adaptive and tune datasets were not streamed).


def contents(path):
    out = {}
    with h5py.File(path) as f:
        out["/"] = {k: f.attrs[k] for k in f.attrs if k != "created"}

        def visit(name, obj):
            out[name + "@"] = {k: obj.attrs[k] for k in obj.attrs if k not in ("created", "DIMENSION_LIST", "REFERENCE_LIST")}
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]

        f.visititems(visit)
    return out


def bundled_f16() -> str:
    """configs/f16.toml ([design.tune] and [design.adaptive] tables) on a 3 x 4 grid, no scenarios."""
    text = (ROOT / "configs" / "f16.toml").read_text().split("[[simulate]]")[0]
    grid = "[grid]\naltitude = [0.0, 20000.0, 40000.0]\nairspeed = [150.0, 350.0, 550.0, 750.0]\n\n"
    return re.sub(r"^\[grid\]\n.*?(?=^\[)", grid, text, count=1, flags=re.S | re.M)


@pytest.mark.parametrize("which", ["plain", "adaptive", "bundled-f16"])
def test_streamed_file_equals_assembled_file(tmp_path, which):
    text = {"plain": CONFIG + SECTIONS, "adaptive": CONFIG + DESIGN_LOOPS + "\n" + ADAPTIVE_SECTION + MARGINS_SECTION,
            "bundled-f16": None}[which] or bundled_f16()
    cfg = pipeline.parse_config(text, base_dir=ROOT / "configs")
    plain = pipeline.run(cfg, tmp_path / "plain.h5", chunk_points=5, stream=False)
    streamed = pipeline.run(cfg, tmp_path / "streamed.h5", chunk_points=5, stream=True, workers=2)
    assert (plain.env.feasible == 0).any() and plain.chunks >= 2  # holes; chunks written one after another
    if which == "plain":
        assert sum(len(m.failures) for m in plain.margins) > 0
    a, b = contents(tmp_path / "plain.h5"), contents(tmp_path / "streamed.h5")
    assert a.keys() == b.keys()
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, dict):
            assert x.keys() == y.keys(), key
            for k in x:
                np.testing.assert_array_equal(np.asarray(x[k]), np.asarray(y[k]), err_msg=f"{key} {k}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=key)
    # the summary fields of a streamed result are real; the heavy ones are only in the file
    np.testing.assert_array_equal(streamed.env.feasible, plain.env.feasible)
    np.testing.assert_array_equal(streamed.env.reason, plain.env.reason)
    for p, s in zip(plain.designs, streamed.designs):
        np.testing.assert_array_equal(p.result.designed, s.result.designed)
        assert p.result.reason == s.result.reason
    for p, s in zip(plain.margins, streamed.margins):
        np.testing.assert_array_equal(p.meets_requirements, s.meets_requirements)
        assert [str(x) for x in p.failures] == [str(x) for x in s.failures]
    assert not pipeline.partial_directory(tmp_path / "streamed.h5").exists()

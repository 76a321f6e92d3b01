"""Streamed runs (each chunk written into the file as it finishes) give the same file.

Oracle: the non-streamed run of the same config, which assembles every chunk in memory and
writes each dataset whole. Every dataset and attribute (except creation times) must be equal
to the bit, on a grid with an extra parameter axis, infeasible points and margin failures.
"""

import h5py
import numpy as np
from conftest import DESIGN_SECTIONS

from schedgen.run import pipeline

CONFIG = """
[model]
name = "f16"
[grid]
altitude = { start = 0.0, stop = 40000.0, num = 4 }
airspeed = { start = 150.0, stop = 900.0, num = 5 }
xcg = [0.3, 0.38]
""" + DESIGN_SECTIONS.replace("phase_margin_deg = 45.0", "phase_margin_deg = 60.0")  # some points fail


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


def test_streamed_file_equals_assembled_file(tmp_path):
    cfg = pipeline.parse_config(CONFIG)
    plain = pipeline.run(cfg, tmp_path / "plain.h5", chunk_points=5, stream=False)
    streamed = pipeline.run(cfg, tmp_path / "streamed.h5", chunk_points=5, stream=True, workers=2)
    assert sum(len(m.failures) for m in plain.margins) > 0 and (plain.env.feasible == 0).any()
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

"""Parallel, distributed and resumable runs give exactly the serial result."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
from conftest import DESIGN_SECTIONS

from schedgen.run import pipeline
from schedgen.run.chunks import plan_chunks

CONFIG = """
[model]
name = "f16"
[grid]
altitude = { start = 0.0, stop = 40000.0, num = 5 }
airspeed = { start = 150.0, stop = 900.0, num = 6 }
""" + DESIGN_SECTIONS

DATASETS = ("trim/x", "trim/u", "trim/feasible", "trim/reason", "linear/A", "design/lateral/K_Px",
            "design/pitch/K_I", "margins/lateral/input_pm_deg", "margins/pitch/output_gm_lower_db",
            "margins/lateral/failures")


def assert_same_files(a, b):
    with h5py.File(a) as fa, h5py.File(b) as fb:
        for name in DATASETS:
            np.testing.assert_array_equal(fa[name][()], fb[name][()], err_msg=name)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    d = tmp_path_factory.mktemp("serial")
    cfg = pipeline.parse_config(CONFIG)
    out = d / "serial.h5"
    pipeline.run(cfg, out, workers=1, chunk_points=12)
    return cfg, out


def test_chunk_plan_covers_the_grid_once():
    cfg = pipeline.parse_config(CONFIG.replace('[grid]', '[grid]\nxcg = [0.3, 0.35]'))
    chunks = plan_chunks(cfg, 12)
    points = np.concatenate([c.points(cfg.shape) for c in chunks])
    assert sorted(points.tolist()) == list(range(int(np.prod(cfg.shape))))


def test_workers_give_identical_results(serial, tmp_path):
    cfg, ref = serial
    out = tmp_path / "par.h5"
    result = pipeline.run(cfg, out, workers=2, chunk_points=12)
    assert result.chunks == 3
    assert_same_files(ref, out)
    assert not pipeline.partial_directory(out).exists()


def test_dask_local_cluster_gives_identical_results(serial, tmp_path):
    pytest.importorskip("dask.distributed")
    cfg, ref = serial
    out = tmp_path / "dask.h5"
    pipeline.run(cfg, out, workers=2, dask=True, chunk_points=12)
    assert_same_files(ref, out)


def test_killed_run_resumes_from_finished_chunks(serial, tmp_path):
    """Kill a real `schedgen run` part way (SIGKILL, as a crash or OOM would), then --resume."""
    _, ref = serial
    cfg_path = tmp_path / "f16.toml"
    cfg_path.write_text(CONFIG)
    out = tmp_path / "out.h5"
    partial = pipeline.partial_directory(out)
    cmd = [sys.executable, "-m", "schedgen.cli", "run", str(cfg_path), "-o", str(out), "-j", "1", "-q", "--chunk-points", "6"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(partial.glob("chunk_*.npz"))) < 2 and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.skip("the run finished before it could be interrupted")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    kept = len(list(partial.glob("chunk_*.npz")))
    if out.exists():
        pytest.skip("the run finished before it could be interrupted")
    assert 2 <= kept <= 5  # finished chunks survive the kill; no final file exists yet
    done = subprocess.run([c for c in cmd if c != "-q"] + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{kept} resumed" in done.stdout
    assert_same_files(ref, out)
    assert not partial.exists()


def test_resume_ignores_chunks_of_another_config(serial, tmp_path):
    cfg, ref = serial
    out = tmp_path / "o.h5"
    other = pipeline.parse_config(CONFIG.replace("integral = [10.0]", "integral = [20.0]"))
    partial = pipeline.partial_directory(out)
    # leave chunks of a different config behind, as an interrupted run would
    from schedgen.run.chunks import compute_chunk
    from schedgen.run.parallel import ChunkStore

    chunks = plan_chunks(other, 12)
    store = ChunkStore(partial, f"{other.sha256}:trim,design,margins:12")
    store.save(compute_chunk(other, chunks[0]))
    result = pipeline.run(cfg, out, workers=1, resume=True, chunk_points=12)
    assert result.resumed == 0
    assert_same_files(ref, out)


@pytest.mark.parametrize("n_alt, n_spd, points", [(40, 40, 512), (40, 40, 256), (7, 3, 10), (5, 6, 1000), (500, 500, 512)])
def test_chunks_are_whole_rows_shared_out_evenly(n_alt, n_spd, points):
    from schedgen.cli.stages import run as run_command
    from schedgen.run.chunks import CHUNK_POINTS

    cfg = pipeline.parse_config(CONFIG.replace("num = 5", f"num = {n_alt}").replace("num = 6", f"num = {n_spd}"))
    chunks = plan_chunks(cfg, points)
    rows = [c.rows[1] - c.rows[0] for c in chunks]
    assert sum(rows) == n_alt and chunks[0].rows[0] == 0 and all(a.rows[1] == b.rows[0] for a, b in zip(chunks, chunks[1:]))
    assert max(rows) - min(rows) <= 1
    assert max(rows) <= max(1, -(-points // n_spd))  # at most the rows that hold chunk_points
    import inspect

    # the CLI's default is the API's
    assert inspect.signature(run_command).parameters["chunk_points"].default == CHUNK_POINTS


def test_chunk_files_are_not_flushed_but_the_schedule_is(serial, tmp_path, monkeypatch):
    """fsync is for the result: a chunk file a power cut leaves partial fails its checksum and
    is recomputed, so the resume store saves without one (~10 ms each); the schedule is flushed."""
    import schedgen.safe_io as safe_io

    synced = []
    monkeypatch.setattr(safe_io, "_fsync_path", lambda path: synced.append(os.path.basename(path)))
    cfg, _ = serial
    out = tmp_path / "one.h5"
    pipeline.run(cfg, out, workers=1, chunk_points=12)
    assert len(plan_chunks(cfg, 12)) > 1 and len(synced) == 1 and synced[0].startswith(".one.h5.")

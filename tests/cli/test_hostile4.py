"""Fourth hostile-input sweep: the leftovers of the third, then one lean test per failure class
found. Every case asserts the exit code and a one-line stderr naming the field, the value and
what was expected; file cases also that nothing was written or the file is unchanged.
"""

from __future__ import annotations

import io
import shutil
import zipfile

import h5py
import numpy as np
import pytest
from conftest import (
    ADAPTIVE_2X2,
    DESIGN_LOOPS,
    F16_2X2,
    cli,
    digest,
    messages,
    one_line,
    refused,
)

from schedgen.cli.exit_codes import USAGE_ERROR, USER_ERROR
from schedgen.config import parse_config

# 2 x 2 F-16, the pitch loop and an adaptive (observer) lateral loop
CONFIG = ADAPTIVE_2X2

SCENARIO = """
[[simulate]]
name = "s"
where = [{ altitude = 10000.0, airspeed = 500.0 }]
duration = 1.0
rate = 50.0
[simulate.commands]
p_stab = { type = "step", amplitude = 0.3, start = 0.2 }
"""


@pytest.fixture(scope="module")
def sched(adaptive_2x2):
    return adaptive_2x2  # built once for both sweeps (tests/conftest.py)


@pytest.fixture
def copy(sched, tmp_path):
    dst = tmp_path / "s.h5"
    shutil.copyfile(sched, dst)
    return dst


# ================================================================================ leftovers of the third sweep


@pytest.mark.parametrize("value, shown", [
    ("1e-300", "rate_limits.elevator: got 1e-300 deg/s, expected a value between 1e-06 and 1e+06 deg/s"),
    ("1e300", "got 1e+300 deg/s"),
])
def test_absurd_rate_limits_arerefused(value, shown):
    """A 1e-300 deg/s rate limit (a surface frozen at trim) and 1e300 (no limit) were accepted."""
    line = refused(CONFIG + SCENARIO + f"[rate_limits]\nelevator = {value}\n", shown)
    assert "omit the entry for no rate limit" in line
    parse_config(CONFIG + SCENARIO + "[rate_limits]\nelevator = 60.0\nthrottle = 1e-6\n")  # within the bound


@pytest.mark.parametrize("signal, shown", [
    # at 50 Hz (period 0.02 s): a 0.005 s pulse falls between two samples, a 0.03 s repeat aliases
    ('{ type = "pulse", amplitude = 0.3, start = 0.2, width = 0.005 }', "width: got 0.005 s, expected at least the controller period 0.02 s"),
    ('{ type = "doublet", amplitude = 0.3, start = 0.2, width = 0.001, repeat = 0.002 }', "width: got 0.001 s"),
    ('{ type = "pulse", amplitude = 0.3, start = 0.2, width = 0.02, repeat = 0.03 }',
     "repeat: got 0.03 s, expected at least two controller periods (0.04 s)"),
    ('{ type = "pulse", amplitude = 0.3, start = 0.2, width = 0.5, repeat = 0.2 }', "repeat: got 0.2, expected a period >= the pulse's length"),
])
def test_sub_period_pulses_and_repeats_arerefused(signal, shown):
    text = CONFIG + SCENARIO.replace('{ type = "step", amplitude = 0.3, start = 0.2 }', signal)
    refused(text, "simulate[0].commands.p_stab.", shown)
    ok = SCENARIO.replace('{ type = "step", amplitude = 0.3, start = 0.2 }',
                          '{ type = "pulse", amplitude = 0.3, start = 0.2, width = 0.02, repeat = 0.04 }')
    parse_config(CONFIG + ok)  # one period wide, two periods apart: what the law can fly


@pytest.mark.parametrize("table, shown", [
    ("noise = { p = 1e300 }", "simulate[0].uncertainty.noise.p: got 1e+300 rad/s, expected a value between 0 and 1e+06 rad/s"),
    ('matched = { aileron = { beta = 1e300 } }', "simulate[0].uncertainty.matched.aileron.beta: got 1e+300, expected a coefficient"),
    ('matched = { aileron = { "abs(beta)*p" = -1e7 } }', "of magnitude at most 1e+06"),
])
def test_absurd_uncertainty_isrefused(table, shown):
    refused(CONFIG + SCENARIO + f"[simulate.uncertainty]\n{table}\n", shown)


@pytest.mark.parametrize("args, shown", [
    (("lookup", "{s}", "--altitude", "0x10", "--airspeed", "400"), "--altitude: got '0x10', expected a finite number"),
    (("lookup", "{s}", "--altitude", "nan", "--airspeed", "400"), "--altitude: got 'nan', expected a finite number"),
    (("lookup", "{s}", "--at", "altitude=0x10", "--airspeed", "400"), "--at altitude: got '0x10', expected a finite number"),
    (("lookup", "{s}", "--at", "altitude=inf", "--airspeed", "400"), "--at altitude: got 'inf'"),
    (("lookup", "{s}", "--method", "spline"), "--method: got 'spline', expected one of ['linear', 'nearest', 'cubic']"),
    (("plot", "{s}", "-o", "{d}/png", "--at", "altitude=1e999,airspeed=400"), "--at altitude: got '1e999'"),
    (("report", "{s}", "-o", "{d}/r.html", "--at", "altitude=1_0x,airspeed=400"), "--at altitude: got '1_0x'"),
    (("simulate", "{s}", "--histories", "altitude=nan,airspeed=400"), "altitude: got 'nan', expected a finite number"),
    (("check", "{s}", "--limit", "-1"), "--limit: got '-1', expected an integer >= 0"),
    (("run", "{d}/c.toml", "-o", "{d}/o.h5", "-j", "100000"), "--workers / -j: got '100000', expected an integer from 1 to"),
    (("run", "{d}/c.toml", "-o", "{d}/o.h5", "--chunk-points=1.5"), "--chunk-points: got '1.5', expected an integer >= 1"),
    (("trim", "{d}/c.toml", "-o", "{d}/o.h5", "--max-points", "1e6"), "--max-points: got '1e6', expected an integer >= 1"),
    (("run", "{d}/c.toml", "-o", "{d}/o.h5", "--bogus"), "No such option: --bogus"),
    (("lookup",), "Missing argument"),
])
def test_bad_option_values_are_one_line_usage_errors(sched, tmp_path, args, shown):
    """Typer printed usage, a hint and the message on three lines (a box on a terminal), without
    the value; '--at altitude=0x10' and '--altitude nan' were exit 1, '--altitude 0x10' exit 2."""
    (tmp_path / "c.toml").write_text(CONFIG)
    code, out, err = cli(*(a.format(s=sched, d=tmp_path) for a in args))
    assert code == USAGE_ERROR, err
    line = one_line(err, "error: ", shown)
    assert line.startswith("error: ") and "Usage:" not in err and out == ""
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "png").exists()
    if args[0] == "lookup" and "--at" in args:  # lookup takes 'a=1,b=2' as plot and report do (it was a bad value)
        assert cli("lookup", sched, "--at", "altitude=0,airspeed=400", "-l", "pitch")[0] == 0
    code, out, err = cli()  # schedgen alone still prints its help
    assert code == USAGE_ERROR and "Commands" in out + err


def test_design_finds_a_loop_name_case_clash_before_the_work(copy, tmp_path, monkeypatch):
    """'design --config' with loop 'Pitch' designed every point, then refused the write."""
    from schedgen.run import pipeline

    pitch = "[[design]]" + DESIGN_LOOPS.split("[[design]]")[1]
    cfg = tmp_path / "P.toml"
    cfg.write_text(F16_2X2 + pitch.replace('name = "pitch"', 'name = "Pitch"'))

    def no_work(*a, **k):
        raise AssertionError("designed before the clash was found")

    monkeypatch.setattr(pipeline, "design_envelope", no_work)
    before = digest(copy)
    code, _, err = cli("design", copy, "--config", cfg)
    assert code == USER_ERROR
    one_line(err, "loop 'Pitch' differs from the file's loop 'pitch' only in case")
    assert digest(copy) == before


def _bomb(tmp_path, megabytes: int) -> bytes:
    """A valid-looking chunk archive whose one deflated member expands to ``megabytes`` MB of zeros."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        with z.open("a0.npy", "w", force_zip64=True) as fp:
            np.lib.format.write_array_header_1_0(fp, {"descr": "|u1", "fortran_order": False, "shape": (megabytes << 20,)})
            block = bytes(1 << 20)
            for _ in range(megabytes):
                fp.write(block)
        z.writestr("meta.npy", _npy(np.frombuffer(b"{}", np.uint8)))
        z.writestr("sha256.npy", _npy(np.frombuffer(b"0" * 64, np.uint8)))
    return buf.getvalue()


def _npy(a: np.ndarray) -> bytes:
    b = io.BytesIO()
    np.save(b, a)
    return b.getvalue()


def test_a_chunk_file_cannot_be_a_compression_bomb(tmp_path):
    """A 100 kB chunk file expanding to 100 MB was decompressed whole before its checksum failed
    (a 2 MB file could ask for 2 GB); a member or file larger than the chunk can hold was read too."""
    import tracemalloc

    from schedgen.run.chunks import Chunk
    from schedgen.run.store import ChunkStore, loads

    data = _bomb(tmp_path, 100)
    assert len(data) < 1_000_000
    store = ChunkStore(tmp_path / "partial", "tag", max_bytes_per_point=1e4)
    chunk = Chunk(0, (), (0, 1))
    (tmp_path / "partial").mkdir()
    store._path(chunk).write_bytes(data)
    tracemalloc.start()
    try:
        assert store.load(chunk, (1, 2)) is None
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10_000_000, peak
    assert "holds a compressed member" in store.damaged[0]
    # an npy header declaring more values than its (stored) member holds is refused unallocated
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, {"descr": "<f8", "fortran_order": False, "shape": (10**13,)})
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("a0.npy", head.getvalue() + bytes(8))
    with pytest.raises(Exception, match=r"'a0.npy' declares \(10000000000000,\) float64 values, more than it holds"):
        loads(buf.getvalue())
    # a file larger than its points can hold is not read
    store._path(chunk).write_bytes(bytes(5_000_000))
    assert store.load(chunk, (1, 2)) is None
    assert "larger than the 4,020,000 bytes a chunk of 2 points can hold" in store.damaged[1]


# ================================================================================ found by this sweep


def test_integers_beyond_the_float_range_are_config_errors():
    """An axis value of 401 digits was 'internal error: OverflowError'; one of 5001 digits a raw
    ValueError from tomllib (Python's int-string limit)."""
    refused(F16_2X2.replace("[0.0, 20000.0]", "[0, 1" + "0" * 400 + "]"),
             "grid.altitude[1]: got an integer of about 401 digits, expected a finite number")
    refused(F16_2X2.replace("xcg = 0.35", "xcg = 1" + "0" * 5000), "config: not valid TOML: an integer literal too long")
    assert parse_config(F16_2X2.replace("[0.0, 20000.0]", "[0, 20000]")).shape == (2, 2)  # small ints are numbers


def _external(f, target):
    del f["design/pitch/K_Px"]
    f["design/pitch/K_Px"] = h5py.ExternalLink(str(target), "/design/pitch/K_Px")


def _unwritten(f):
    shape = f["design/pitch/K_I"].shape
    del f["design/pitch/K_I"]
    f["design/pitch"].create_dataset("K_I", shape=shape, dtype="f8")  # h5py: created, never written


@pytest.mark.parametrize("tamper, shown", [
    (_external, "/design/pitch/K_Px: is an external link to"),
    (_unwritten, "/design/pitch/K_I: was never written (no storage allocated"),
])
def test_external_links_and_unwritten_datasets_arerefused(copy, sched, tmp_path, tamper, shown):
    """An external link made every reader serve another file's data as this file's (and would
    block on a FIFO); a dataset created but never written read as zeros: zero gains at designed
    nodes, served by lookup and export-c."""
    other = tmp_path / "other.h5"
    shutil.copyfile(sched, other)
    with h5py.File(copy, "r+") as f:
        tamper(f, other) if tamper is _external else tamper(f)
    before = digest(copy)
    for args in (("lookup", copy, "--altitude", "0", "--airspeed", "400"), ("export-c", copy, "-o", tmp_path / "g.h"),
                 ("margins", copy)):
        code, _, err = cli(*args)
        assert code == USER_ERROR, (args, err)
        one_line(err, shown)
    assert digest(copy) == before and not (tmp_path / "g.h").exists()


HOLD = """
import sys, time, h5py
f = h5py.File(sys.argv[1], "a")
print("open", flush=True)
time.sleep(30)
"""


def test_a_schedule_locked_by_another_writer_is_named_as_such(copy, tmp_path):
    """An h5py session holding the file open for writing gave 'not HDF5, truncated or corrupt?'."""
    import os
    import subprocess
    import sys

    if os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() == "FALSE":
        pytest.skip("HDF5 file locking is off")
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(copy)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        for args in (("lookup", copy, "--altitude", "0", "--airspeed", "400"), ("design", copy),
                     ("export-c", copy, "-o", tmp_path / "g.h")):
            code, _, err = cli(*args)
            assert code == USER_ERROR, err
            line = one_line(err, "is open for writing in another program (its HDF5 file lock is held)")
            assert "corrupt" not in line
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("extra, shown", [
    (("--dask", "--scheduler", "tcp://127.0.0.1:9"), "--dask and --scheduler 'tcp://127.0.0.1:9' contradict each other"),
    (("-j", "2", "--scheduler", "tcp://127.0.0.1:9"), "--workers / -j 2 with --scheduler"),
])
def test_contradicting_run_options_are_usage_errors(tmp_path, extra, shown):
    """--dask with --scheduler silently used the scheduler (after a 10 s connect timeout), and -j
    was ignored with --scheduler."""
    import time

    (tmp_path / "c.toml").write_text(CONFIG)
    t0 = time.perf_counter()
    code, _, err = cli("run", tmp_path / "c.toml", "-o", tmp_path / "o.h5", "-q", *extra)
    assert code == USAGE_ERROR and time.perf_counter() - t0 < 5
    one_line(err, shown)
    assert not (tmp_path / "o.h5").exists()


def test_an_edited_axes_order_isrefused(copy):
    """'axes' = 'airspeed,altitude' on the 2 x 2 grid passed every shape check: lookup read the
    altitude breakpoints as airspeeds and served the gains of other nodes."""
    with h5py.File(copy, "r+") as f:
        f.attrs["axes"] = "airspeed,altitude"
    code, _, err = cli("lookup", copy, "--altitude", "0", "--airspeed", "600")
    assert code == USER_ERROR
    one_line(err, "dimension 0 is scaled by", "/altitude, but the root attribute 'axes' 'airspeed,altitude' puts 'airspeed' there")


def test_design_margins_and_check_refuse_a_config_of_another_envelope(copy, tmp_path):
    """'design --config' with another [grid] or [model] designed on the file's envelope and stored
    that config as the design's own (the provenance said xcg 0.25, the gains were for 0.35)."""
    cfg = tmp_path / "other.toml"
    before = digest(copy)
    for old, new, section, commands in (("[0.0, 20000.0]", "[0.0, 30000.0]", "[grid]", ("design", "margins", "check")),
                                        ("xcg = 0.35", "xcg = 0.25", "[model]", ("design",))):
        cfg.write_text(CONFIG.replace(old, new, 1))
        for command in commands:
            code, _, err = cli(command, copy, "--config", cfg)
            assert code == USER_ERROR, err
            one_line(err, f"{command}: --config", f"{section} differs from the one the schedule was trimmed with", "remove")
    cfg.write_text(CONFIG.replace("[0.0, 20000.0]", "[0.0, 30000.0]") + SCENARIO)  # simulate flies the file's grid
    code, _, err = cli("simulate", copy, "-q", "--config", cfg)
    assert code == USER_ERROR
    one_line(err, "simulate: --config", "[grid] differs from the one the schedule was trimmed with")
    assert digest(copy) == before
    cfg.write_text(CONFIG.replace("integral = [10.0]", "integral = [20.0]"))  # same envelope: fine
    assert cli("design", copy, "--config", cfg)[0] == 0


def test_a_model_file_that_is_not_a_regular_file_is_named_as_such(tmp_path):
    """A directory or FIFO named as the model's .py or JSBSim .xml was 'does not exist'."""
    import os

    os.mkfifo(tmp_path / "m.py")
    (tmp_path / "plane.xml").mkdir()
    for name, shown in (("m.py:build", "file"), ("jsbsim:plane.xml", "JSBSim aircraft file")):
        cfg = tmp_path / "c.toml"
        cfg.write_text(F16_2X2.replace('name = "f16"', f'name = "{name}"').replace("parameters = { xcg = 0.35 }\n", ""))
        code, _, err = cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")
        assert code == USER_ERROR
        one_line(err, f"model.name: {shown} '", "is not a regular file (a directory, FIFO or device)")


def test_a_chunk_file_that_is_a_fifo_or_device_does_not_hang_the_resume(tmp_path):
    """--resume opened FILE.h5.partial/chunk_000000.npz as it found it: a FIFO blocked for ever,
    a symbolic link to /dev/zero read until memory ran out."""
    import os
    import threading

    from schedgen.run.chunks import Chunk
    from schedgen.run.store import ChunkStore

    (tmp_path / "partial").mkdir()
    store = ChunkStore(tmp_path / "partial", "tag", max_bytes_per_point=1e4)
    fifo, zero = Chunk(0, (), (0, 1)), Chunk(1, (), (1, 2))
    os.mkfifo(store._path(fifo))
    store._path(zero).symlink_to("/dev/zero")
    got = []
    t = threading.Thread(target=lambda: got.extend(store.load(c, (2, 2)) for c in (fifo, zero)), daemon=True)
    t.start()
    t.join(timeout=5)
    assert not t.is_alive(), "the resume store blocked on a chunk file"
    assert got == [None, None] and all("not a regular file" in d for d in store.damaged)


def test_run_never_deletes_a_users_files_beside_the_output(tmp_path):
    """A directory 'results.h5.partial' (the resume store's name) was removed whole, with the
    user's files in it, by 'run -o results.h5'; only schedgen's chunk files are its to remove."""
    (tmp_path / "c.toml").write_text(CONFIG)
    mine = tmp_path / "results.h5.partial"
    mine.mkdir()
    (mine / "notes.txt").write_text("flight test notes")
    code, _, err = cli("run", tmp_path / "c.toml", "-o", tmp_path / "results.h5", "-q", "-j", "1", "--chunk-points", "2")
    assert code == 0, err
    assert (mine / "notes.txt").read_text() == "flight test notes" and not list(mine.glob("chunk_*"))
    code, _, err = cli("run", tmp_path / "c.toml", "-o", tmp_path / "fresh.h5", "-q", "-j", "1")
    assert code == 0 and not (tmp_path / "fresh.h5.partial").exists()  # its own store is removed


def test_adaptive_flights_without_an_adaptive_loop_are_refused_before_the_work(tmp_path):
    """controllers = ["adaptive"] with no [design.adaptive] failed after trim, design and margins."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(F16_2X2 + DESIGN_LOOPS + SCENARIO.replace('rate = 50.0', 'rate = 50.0\ncontrollers = ["adaptive"]'))
    code, _, err = cli("run", cfg, "-o", tmp_path / "o.h5", "-q", "-j", "1")
    assert code == USER_ERROR
    one_line(err, "simulate[0].controllers: got ['adaptive'], but no [[design]] loop has a [design.adaptive] table")
    assert not (tmp_path / "o.h5.partial").exists() and not (tmp_path / "o.h5").exists()
    parse_config(CONFIG + SCENARIO.replace('rate = 50.0', 'rate = 50.0\ncontrollers = ["adaptive"]'))  # with one: fine


def test_a_broken_stored_config_is_named_as_the_files(copy):
    """An edited root 'config' attribute gave 'config: not valid TOML ...' from design, margins
    and check: the user looked for the error in their own config files."""
    with h5py.File(copy, "r+") as f:
        f.attrs["config"] = "[[[ edited"
    before = digest(copy)
    for command in ("design", "margins", "check"):
        code, _, err = cli(command, copy)
        assert code == USER_ERROR
        one_line(err, f"{command}: the configuration stored in '{copy}' (root attribute 'config') cannot be used",
                 "not valid TOML")
    assert digest(copy) == before


def test_bode_ticks_are_numbers_and_plots_outside_the_grid_arerefused(sched, tmp_path, monkeypatch):
    """With mathtext off (third sweep) every Bode plot's frequency axis read '$\\mathdefault{10^{-2}}$';
    'plot --at altitude=1e9' drew the clamped grid edge under the title 'altitude 1e+09 ft'."""
    pytest.importorskip("matplotlib")
    from schedgen.export import figures
    from schedgen.export.point import plot_point

    labels = []

    def keep_labels(fig, path):  # the Bode figure's tick labels as drawn; nothing saved (fast)
        if path.name.startswith("bode"):
            fig.canvas.draw()
            labels.extend(t.get_text() for ax in fig.axes for t in ax.get_xticklabels())
        return path

    monkeypatch.setattr(figures, "save_figure", keep_labels)
    plot_point(sched, tmp_path / "png", {"altitude": 10000.0, "airspeed": 500.0}, ["pitch"])
    assert "0.1" in labels and "10" in labels and not [t for t in labels if "$" in t or "mathdefault" in t]
    for command, out in (("plot", tmp_path / "far"), ("report", tmp_path / "far.html")):
        code, _, err = cli(command, sched, "-o", out, "--at", "altitude=1e9,airspeed=500")
        assert code == USER_ERROR
        one_line(err, "altitude = 1e+09 is outside the grid range [0, 20000] ft")
        assert not out.exists() or not any(out.iterdir())


def test_resumed_chunks_that_do_not_fit_are_recomputed_with_a_note(tmp_path):
    """A chunk file with the right tag and a valid digest is still data anyone can write: one
    missing a loop gave 'internal error: IndexError', one with NaN gains at designed points a
    file every reader refuses."""
    import dataclasses

    from schedgen.run import pipeline
    from schedgen.run.chunks import STAGES, plan_chunks
    from schedgen.run.parallel import ChunkStore, execute, work_tag
    from schedgen.run.store import dumps, loads

    (tmp_path / "c.toml").write_text(CONFIG)
    cfg = pipeline.load_config(tmp_path / "c.toml")
    made = tmp_path / "made.partial"
    execute(cfg, plan_chunks(cfg, 2), STAGES, store=ChunkStore(made, work_tag(cfg, STAGES, 2)))

    def drop_loop(r):
        return dataclasses.replace(r, designs=r.designs[:1], margins=r.margins[:1])

    def nan_gains(r):
        d = r.designs[0]
        r.designs[0] = dataclasses.replace(d, result=dataclasses.replace(d.result, K_I=np.full_like(d.result.K_I, np.nan)))
        return r

    # (fifth sweep) such chunks are now found when loaded (store.check_fits) and recomputed with a
    # note, before anything is merged; the run's own result is then the file
    for edit, shown in ((drop_loop, "its loops are not the config's ['pitch', 'lateral']"),
                        (nan_gains, "/design/pitch/K_I: is not finite")):
        out = tmp_path / f"{edit.__name__}.h5"
        partial = pipeline.partial_directory(out)
        shutil.copytree(made, partial)
        chunk = sorted(partial.glob("chunk_*"))[0]
        tag, result = loads(chunk.read_bytes())
        chunk.write_bytes(dumps(edit(result), tag))
        code, _, err = cli("run", tmp_path / "c.toml", "-o", out, "--resume", "-j", "1", "--chunk-points", "2")
        assert code == 0, err
        notes = [ln for ln in err.splitlines() if ln.startswith("note:")]
        assert len(notes) == 1 and "Traceback" not in err, err
        one_line(notes[0], "1 damaged chunk file(s)", "were recomputed", shown)
        with h5py.File(out) as f:
            assert np.isfinite(f["design/pitch/K_I"][()]).all() and "lateral" in f["design"]


def test_resume_with_another_chunk_size_says_so(tmp_path):
    """The note named 'another config, model source or schedgen version' when only --chunk-points changed."""
    from schedgen.run import pipeline
    from schedgen.run.chunks import STAGES, plan_chunks
    from schedgen.run.parallel import ChunkStore, execute, work_tag

    (tmp_path / "c.toml").write_text(CONFIG)
    cfg = pipeline.load_config(tmp_path / "c.toml")
    out = tmp_path / "o.h5"
    execute(cfg, plan_chunks(cfg, 2)[:1], STAGES, store=ChunkStore(pipeline.partial_directory(out), work_tag(cfg, STAGES, 2)))
    code, _, err = cli("run", tmp_path / "c.toml", "-o", out, "--resume", "-j", "1", "--chunk-points", "4")
    assert code == 0
    one_line(messages(err), "came from other work", "--chunk-points", "recomputed")


def test_python_run_refuses_bad_workers_and_chunk_sizes(tmp_path):
    """pipeline.run(workers=0 or 1.5, chunk_points=-5) ran anyway; chunk_points='a' was a raw ValueError."""
    from schedgen.errors import SchedgenError
    from schedgen.run import pipeline

    (tmp_path / "c.toml").write_text(F16_2X2)
    cfg = pipeline.load_config(tmp_path / "c.toml")
    for kw, shown in (({"workers": 0}, "workers = 0"), ({"workers": 1.5}, "workers = 1.5"),
                      ({"chunk_points": -5}, "chunk_points = -5"), ({"chunk_points": "a"}, "chunk_points = 'a'")):
        with pytest.raises(SchedgenError, match=f"run: {shown}, expected an integer >= 1"):
            pipeline.run(cfg, tmp_path / "o.h5", **kw)
    assert not (tmp_path / "o.h5").exists()

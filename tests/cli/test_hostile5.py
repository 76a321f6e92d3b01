"""Fifth hostile-input sweep: the known leftovers of the fourth (float contract of the stored
tables, absurd [[simulate]] numbers, outputs that cannot be files, a quiet -q, forged resume
chunks), then one lean test per failure class found. Every case asserts the exit code and a
one-line stderr naming the field or dataset, the value and what was expected; file cases also
that nothing was written or the file is unchanged.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil

import h5py
import numpy as np
import pytest
from conftest import ADAPTIVE_2X2, F16_2X2, cli, digest, one_line, refused

from schedgen.cli.exit_codes import USER_ERROR
from schedgen.config import parse_config

CONFIG = ADAPTIVE_2X2  # 2 x 2 F-16, the pitch loop and an adaptive (observer) lateral loop

SCENARIO = """
[[simulate]]
name = "s"
where = [{ altitude = 10000.0, airspeed = 500.0 }]
duration = 0.1
rate = 50.0
histories = [0]
[simulate.commands]
p_stab = { type = "step", amplitude = 0.3, start = 0.02 }
"""


@pytest.fixture(scope="module")
def simulated(adaptive_2x2, tmp_path_factory):
    """The session's 2 x 2 schedule with one 0.1 s flight (its /simulation group) added."""
    d = tmp_path_factory.mktemp("hostile5")
    path = d / "sim.h5"
    shutil.copyfile(adaptive_2x2, path)
    (d / "sim.toml").write_text(CONFIG + SCENARIO)
    code, _, err = cli("simulate", path, "--config", d / "sim.toml", "-q")
    assert code == 0, err
    return path


# ================================================================================ 1. the float contract


TABLES = [
    ("design/pitch/K_I", "i8"), ("design/lateral/K_Px", "?"), ("design/pitch/A_ref", "i4"), ("design/pitch/x_trim", "u1"),
    ("design/pitch/A_p", "i8"), ("design/pitch/poles_real", "i2"), ("design/lateral/adaptive/P", "i4"),
    ("design/lateral/adaptive/gamma", "i8"), ("trim/x", "i8"), ("linear/B", "?"), ("margins/pitch/input_pm_deg", "i8"),
    ("altitude", "i8"), ("simulation/s/rise_time", "?"), ("simulation/s/history/x", "i2"), ("simulation/s/history/time", "i8"),
]


def _retyped(f, name, dtype):
    data = f[name][()]
    group, key = f[name].parent, name.rsplit("/", 1)[-1]
    del f[name]
    group.create_dataset(key, data=np.nan_to_num(data).astype(dtype))


def _shown(name, dtype):
    return f"/{name}: has dtype {np.dtype(dtype)}, expected floating-point numbers (float64, as schedgen writes)"


def test_integer_and_boolean_tables_arerefused(simulated):
    """Integer or boolean gains, models, trims, margins, metrics and axes were accepted by every
    reader (an integer table has no NaN for a hole; a bool K_Px served gains of 0 and 1). Each
    table retyped in an in-memory copy, validated as every reader does."""
    import io

    from schedgen.errors import ScheduleFileError
    from schedgen.schedule.validate import validate_schedule

    image = simulated.read_bytes()
    for name, dtype in TABLES:
        with h5py.File(io.BytesIO(image), "r+") as f:
            _retyped(f, name, dtype)
            with pytest.raises(ScheduleFileError) as exc:
                validate_schedule(f, "s.h5")
            assert _shown(name, dtype) in str(exc.value), (name, str(exc.value))


@pytest.mark.parametrize("name, dtype", [TABLES[0], TABLES[6]])
def test_retyped_tables_are_one_line_for_every_reader(simulated, tmp_path, name, dtype):
    path = tmp_path / "s.h5"
    shutil.copyfile(simulated, path)
    with h5py.File(path, "r+") as f:
        _retyped(f, name, dtype)
    before = digest(path)
    for args in (("lookup", path, "--altitude", "0", "--airspeed", "400"), ("margins", path, "-q")):
        code, out, err = cli(*args)
        assert code == USER_ERROR, (args, err)
        one_line(err, _shown(name, dtype))
    assert digest(path) == before


# ================================================================================ 2. absurd [[simulate]] numbers


STEP = '{ type = "step", amplitude = 0.3, start = 0.02 }'


@pytest.mark.parametrize("old, new, shown", [
    ("amplitude = 0.3", "amplitude = 1e300",
     "simulate[0].commands.p_stab.amplitude: got 1e+300, expected a value between -1e+06 and 1e+06; a deviation from trim"),
    ("amplitude = 0.3", "amplitude = -1e7", "amplitude: got -1e+07"),
    (STEP, '{ type = "table", times = [0.0, 1e300], values = [0.0, 0.1] }',
     "simulate[0].commands.p_stab.times[1]: got 1e+300 s, expected a value between -1e+06 and 1e+06 s"),
    (STEP, '{ type = "table", times = [0.0, 0.05], values = [0.0, 1e300] }', "p_stab.values[1]: got 1e+300"),
    (STEP, '{ type = "ramp", amplitude = 0.3, start = 0.02, width = 1e300 }',
     "p_stab.width: got 1e+300 s, expected a value between 0 and 1e+06 s"),
    (STEP, '{ type = "pulse", amplitude = 0.3, start = 0.02, width = 0.02, repeat = 1e300 }', "p_stab.repeat: got 1e+300 s"),
    ("rate = 50.0", "rate = 1e9", "simulate[0].rate: got 1e+09 Hz, expected a value between 1 and 100000 Hz"),
    # 1e300 s at 1e-300 Hz is one controller sample: it passed every bound on samples and RK4 steps
    ("duration = 0.1\nrate = 50.0", "duration = 1e300\nrate = 1e-300\nmax_step = 1e300", "simulate[0].rate: got 1e-300 Hz"),
    ("duration = 0.1", "duration = 1e300", "simulate[0].duration: 1e+300 s at 50 Hz is 5e+301 controller samples"),
    ("[simulate.commands]", '[simulate.inputs]\nthrottle = { type = "step", amplitude = 1e300, start = 0.02 }\n'
                            "[simulate.commands]", "simulate[0].inputs.throttle.amplitude: got 1e+300"),
])
def test_absurd_scenario_numbers_are_refused_when_parsed(old, new, shown):
    """A 1e300 command overflowed the law's integrators (the flight stopped 'not finite'); times
    of 1e300 s and a 1e-300 Hz law sampled once over 1e300 s were accepted."""
    assert old in SCENARIO
    refused(CONFIG + SCENARIO.replace(old, new), shown)
    edge = SCENARIO.replace("amplitude = 0.3", "amplitude = -1e6").replace("rate = 50.0", "rate = 1.0").replace(
        "duration = 0.1", "duration = 2.0")
    parse_config(CONFIG + edge)  # on the bounds: accepted


# ================================================================================ 3. outputs that cannot be files


def _outputs(d):
    (d / "exists").mkdir()
    (d / "ro").mkdir()
    (d / "file.txt").write_text("x")
    os.chmod(d / "ro", 0o555)
    return {
        "an existing directory": (d / "exists", "is a directory"),
        "a name ending in '/'": (f"{d}/new/", "ends with '/', so it names a directory; expected a file name"),
        "a missing parent": (d / "missing" / "x.out", "directory '"),
        "a read-only directory": (d / "ro" / "x.out", "cannot write in directory"),
        "a file as parent": (d / "file.txt" / "x.out", "file.txt"),
    }


FILE_COMMANDS = {
    "run": lambda s, c: ("run", c, "-j", "1", "--no-simulate"),
    "trim": lambda s, c: ("trim", c),
    "export-c": lambda s, c: ("export-c", s),
    "report": lambda s, c: ("report", s),
    "init": lambda s, c: ("init",),
}


@pytest.mark.parametrize("command", list(FILE_COMMANDS))
def test_outputs_that_cannot_be_written_are_refused_before_any_work(adaptive_2x2, tmp_path, monkeypatch, command):
    """'-o results/' wrote a file named 'results' (pathlib drops the slash); plot made the whole
    missing path with mkdir -p. Each case: one line, exit 1, nothing computed, nothing left."""
    from schedgen.export import report
    from schedgen.run import pipeline

    def no_work(*a, **k):
        raise AssertionError("computed before the output was checked")

    for target in (pipeline, "execute"), (pipeline, "trim_envelope"), (report, "_read"):
        monkeypatch.setattr(*target, no_work)
    (tmp_path / "c.toml").write_text(CONFIG)
    work = tmp_path / "w"
    work.mkdir()
    try:
        for case, (out, shown) in _outputs(work).items():
            before = sorted(p.relative_to(work) for p in work.rglob("*"))
            code, _, err = cli(*FILE_COMMANDS[command](adaptive_2x2, tmp_path / "c.toml"), "-o", out, "-q")
            assert code != 0, (command, case)
            one_line(err, "error: ", shown)
            assert sorted(p.relative_to(work) for p in work.rglob("*")) == before, (command, case)
    finally:
        os.chmod(work / "ro", 0o755)


def test_plot_needs_an_existing_parent_and_a_directory(adaptive_2x2, tmp_path):
    (tmp_path / "f.txt").write_text("x")
    for out, shown in ((tmp_path / "a" / "b", f"plot: directory '{tmp_path / 'a'}' does not exist"),
                       (tmp_path / "f.txt", "exists and is not a directory; expected a directory for the PNG files")):
        code, _, err = cli("plot", adaptive_2x2, "-o", out)
        assert code == USER_ERROR
        one_line(err, shown)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]


@pytest.mark.parametrize("command", ["design", "margins", "simulate"])
def test_in_place_updates_of_a_read_only_schedule_are_refused_before_the_work(adaptive_2x2, tmp_path, monkeypatch, command):
    """design, margins and simulate computed everything, then found they could not replace the file."""
    from schedgen.run import pipeline

    def no_work(*a, **k):
        raise AssertionError("computed before the output was checked")

    for name in ("design_envelope", "margins_envelope", "simulate_envelope"):
        monkeypatch.setattr(pipeline, name, no_work)
    path = tmp_path / "s.h5"
    shutil.copyfile(adaptive_2x2, path)
    (tmp_path / "sim.toml").write_text(CONFIG + SCENARIO)
    os.chmod(path, 0o444)
    extra = ("--config", tmp_path / "sim.toml") if command == "simulate" else ()
    code, _, err = cli(command, path, *extra)
    assert code == USER_ERROR
    one_line(err, f"'{path}' is read-only (mode 0444); refusing to replace it")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5", "sim.toml"]


# ================================================================================ 4. -q is quiet


def test_quiet_prints_nothing_but_errors(simulated, tmp_path, monkeypatch):
    """'run -q' printed the stage summaries and the timing table; design, margins, check, the
    exporters and init had no -q at all."""
    from schedgen.export import plot, report

    monkeypatch.setattr(report, "write_report", lambda path, out, *a: out)  # the drawing is not what is tested
    monkeypatch.setattr(plot, "plot_schedule", lambda path, out, *a: [out / "envelope.png"])
    cfg = tmp_path / "c.toml"
    cfg.write_text(F16_2X2 + "[[design]]" + CONFIG.split("[[design]]")[1])  # the pitch loop
    s = tmp_path / "s.h5"
    shutil.copyfile(simulated, s)
    (tmp_path / "sim.toml").write_text(CONFIG + SCENARIO)
    for args in (("run", cfg, "-o", tmp_path / "r.h5", "-j", "1"), ("trim", cfg, "-o", tmp_path / "t.h5"),
                 ("design", s), ("margins", s), ("check", s), ("export-c", s, "-o", tmp_path / "g.h"),
                 ("report", s, "-o", tmp_path / "r.html"), ("plot", s, "-o", tmp_path / "png"),
                 ("init", "-o", tmp_path / "i.toml"), ("simulate", s, "--config", tmp_path / "sim.toml")):
        code, out, err = cli(*args, "-q")
        assert (code, out, err) == (0, "", ""), args
        code, out, err = cli(*args, "-q", "--bogus-option")
        assert code != 0 and "--bogus-option" in err  # errors still say why
    assert (tmp_path / "r.h5").is_file() and (tmp_path / "g.h").is_file()
    code, out, _ = cli("run", cfg, "-o", tmp_path / "r.h5", "-j", "1")
    assert code == 0 and "stage" in out and "wrote" in out  # without -q: the summary


# ================================================================================ 5. forged resume chunks


@pytest.fixture(scope="module")
def made_chunks(tmp_path_factory):
    """A resume store of CONFIG in 2-point chunks (two chunks), as an interrupted run leaves it."""
    from schedgen.run import pipeline
    from schedgen.run.chunks import STAGES, plan_chunks
    from schedgen.run.parallel import ChunkStore, execute, work_tag

    d = tmp_path_factory.mktemp("chunks")
    (d / "c.toml").write_text(CONFIG)
    cfg = pipeline.load_config(d / "c.toml")
    execute(cfg, plan_chunks(cfg, 2), STAGES, store=ChunkStore(d / "made.partial", work_tag(cfg, STAGES, 2)))
    pipeline.run(cfg, d / "clean.h5", workers=1, chunk_points=2)
    return d


def _replace(r, where, **fields):
    d = r.designs[where]
    r.designs[where] = dataclasses.replace(d, result=dataclasses.replace(d.result, **fields))
    return r


def _int_gains(r):
    return _replace(r, 0, K_I=np.round(r.designs[0].result.K_I).astype(np.int64))


def _bool_gains(r):
    return _replace(r, 0, K_Px=r.designs[0].result.K_Px != 0)


def _wrong_shape(r):
    return _replace(r, 0, K_I=np.repeat(r.designs[0].result.K_I, 2, axis=2))


def _nan_model(r):
    r.env.A[...] = np.nan
    return r


def _other_grid(r):
    (n, v, u), spd = r.env.axes
    r.env = dataclasses.replace(r.env, axes=[(n, v + 1000.0, u), spd])
    return r


def _swapped_states(r):
    s = list(r.env.states)
    r.env = dataclasses.replace(r.env, states=[s[1], s[0], *s[2:]])
    return r


def _bad_flag(r):
    r.margins[0] = dataclasses.replace(r.margins[0], stable=np.full_like(r.margins[0].stable, 7))
    return r


def _nan_adaptive(r):
    a = r.designs[1].adaptive
    nan_p = dataclasses.replace(a.design, P=np.full_like(a.design.P, np.nan))
    r.designs[1] = dataclasses.replace(r.designs[1], adaptive=dataclasses.replace(a, design=nan_p))
    return r


FORGERIES = [
    (_int_gains, "/design/pitch/K_I: has dtype int64, expected floating-point numbers"),
    (_bool_gains, "/design/pitch/K_Px: has dtype int8, expected floating-point numbers"),
    (_wrong_shape, "/design/pitch/K_I: has shape (1, 2, 1, 2), expected (1, 2, 1, 1)"),
    (_nan_model, "/linear/A: is not finite (NaN or inf) at the feasible node altitude 0, airspeed 400"),
    (_other_grid, "its breakpoints are not this grid's rows"),
    (_swapped_states, "its states ['alpha', 'vt', 'beta'"),
    (_bad_flag, "/margins/pitch/stable: holds 7, expected 0 or 1"),
    (_nan_adaptive, "/design/lateral/adaptive/P is not finite at a designed node"),
]


def _forge(made_chunks, partial, edit):
    from schedgen.run.store import dumps, loads

    shutil.copytree(made_chunks / "made.partial", partial)
    chunk = sorted(partial.glob("chunk_*"))[0]
    tag, result = loads(chunk.read_bytes())
    chunk.write_bytes(dumps(edit(result), tag))


def test_forged_resume_chunks_are_damaged_when_loaded(made_chunks, tmp_path):
    """A chunk file with the right name, tag and digest but another grid's breakpoints, permuted
    states, integer or boolean gains, other shapes, a flag of 7 or NaN where a value is required
    was merged: silently in the streamed path (written straight into the file), as an error after
    all the work otherwise. Each is now damaged when loaded, with the reason."""
    from schedgen.run import pipeline
    from schedgen.run.chunks import STAGES, plan_chunks
    from schedgen.run.store import ChunkStore, work_tag

    cfg = pipeline.load_config(made_chunks / "c.toml")
    chunks = plan_chunks(cfg, 2)
    for k, (edit, shown) in enumerate(FORGERIES):
        partial = tmp_path / f"{k}.partial"
        _forge(made_chunks, partial, edit)
        store = ChunkStore(partial, work_tag(cfg, STAGES, 2))
        assert store.load(chunks[0], cfg.shape, cfg, STAGES) is None, edit.__name__
        if k == 0:  # the intact chunk beside it is reused
            assert store.load(chunks[1], cfg.shape, cfg, STAGES) is not None
        assert len(store.damaged) == 1 and store.damaged[0].startswith("chunk_000000.npz: "), store.damaged
        assert shown in store.damaged[0], (edit.__name__, store.damaged[0])


@pytest.mark.parametrize("stream", [False, True])
def test_forged_resume_chunks_are_recomputed_never_merged(made_chunks, tmp_path, stream):
    """End to end, the whole-file and the streamed writer: the forged chunk recomputed with a note,
    the file holding the clean run's values."""
    from schedgen.run import pipeline

    out = tmp_path / "o.h5"
    partial = pipeline.partial_directory(out)
    _forge(made_chunks, partial, _int_gains if stream else _swapped_states)
    cfg = pipeline.load_config(made_chunks / "c.toml")
    r = pipeline.run(cfg, out, workers=1, chunk_points=2, resume=True, stream=stream)
    assert r.resumed == 1  # the other chunk, intact, is reused
    assert len(r.notes) == 1 and "1 damaged chunk file(s)" in r.notes[0] and "were recomputed" in r.notes[0], r.notes
    with h5py.File(out) as f, h5py.File(made_chunks / "clean.h5") as g:  # the forged values are nowhere
        for name in ("design/pitch/K_I", "design/pitch/K_Px", "linear/A", "trim/x", "margins/pitch/stable"):
            assert f[name].dtype == g[name].dtype and np.array_equal(f[name][()], g[name][()], equal_nan=True), name
        assert [s.decode() for s in f["state"][()]] == [s.decode() for s in g["state"][()]]
    assert not partial.exists()


# ================================================================================ found by this sweep


def test_a_one_point_range_that_drops_its_stop_isrefused():
    """{ start = 0, stop = 20000, num = 1 } silently gave the one-point axis [0]."""
    refused(F16_2X2.replace("altitude = [0.0, 20000.0]", "altitude = { start = 0.0, stop = 20000.0, num = 1 }"),
             "grid.altitude: num = 1 with start 0 and stop 20000 would keep only the start; expected num >= 2")
    assert parse_config(F16_2X2.replace("altitude = [0.0, 20000.0]", "altitude = { start = 5.0, stop = 5.0, num = 1 }")).shape == (1, 2)


def test_a_command_below_the_trims_resolution_isrefused():
    """A 1e-300 step flew and reported a peak tracking error of 5e292 x amplitude."""
    refused(CONFIG + SCENARIO.replace("amplitude = 0.3", "amplitude = 1e-300"),
             "simulate[0].commands.p_stab.amplitude: got 1e-300, expected 0 or a magnitude of at least 1e-09")
    parse_config(CONFIG + SCENARIO.replace("amplitude = 0.3", "amplitude = 0.0"))  # no command: a trim hold


@pytest.mark.parametrize("args, shape", [
    (("trim",), (100, 100)), (("run", "--no-simulate"), (100, 100)), (("run", "--no-simulate"), (200, 200)),  # the last streamed
])
def test_max_points_does_not_override_memory(tmp_path, monkeypatch, args, shape):
    """'--max-points N' skipped the memory check: 'trim' of a 1e7 x 1e7 grid ran (3 GB and
    growing) until killed, 'run' planned 1e7 chunks (36 s, 2.9 GB) before its disk check."""
    import time

    from schedgen import limits

    monkeypatch.setattr(limits, "_memory", lambda: 1e6)  # a 1 MB machine: no grid of this size fits
    cfg = tmp_path / "c.toml"
    cfg.write_text(F16_2X2.replace("[0.0, 20000.0]", f"{{ start = 0.0, stop = 20000.0, num = {shape[0]} }}")
                   .replace("[400.0, 600.0]", f"{{ start = 400.0, stop = 600.0, num = {shape[1]} }}"))
    t0 = time.perf_counter()
    code, _, err = cli(args[0], cfg, "-o", tmp_path / "o.h5", *args[1:], "--max-points", "10000000", "-j", "1")
    assert code == USER_ERROR and time.perf_counter() - t0 < 5
    one_line(err, f"grid: {shape[0] * shape[1]:,} points", "is more than this machine's memory (1 MB) can hold",
             "use a coarser grid (or a machine with more memory)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_a_file_that_crashes_the_hdf5_library_is_one_line(adaptive_2x2, tmp_path, monkeypatch):
    """A flipped byte in an object header (1 of 25 random flips of a 360 kB schedule) made h5py
    segfault while the validator read a label dataset: no message at all, exit -11. Every reader
    now reads the file once in a forked child first; the child's crash is one line here. (The
    crash is simulated: the damage that causes one depends on the HDF5 build and file layout.)"""
    import signal

    from schedgen.schedule import file as schedule_file

    monkeypatch.setenv("SCHEDGEN_PROBE", "1")  # off in the suite (conftest)
    path = tmp_path / "s.h5"
    shutil.copyfile(adaptive_2x2, path)
    monkeypatch.setattr(schedule_file, "_read_everything", lambda p: os.kill(os.getpid(), signal.SIGSEGV))
    before = digest(path)
    for args in (("lookup", path, "--altitude", "0", "--airspeed", "400"), ("export-c", path, "-o", tmp_path / "g.h"),
                 ("margins", path), ("design", path)):
        code, _, err = cli(*args)
        assert code == USER_ERROR, args
        one_line(err, f"schedule: '{path}' is corrupt: the HDF5 library crashed reading it")
    assert digest(path) == before and not (tmp_path / "g.h").exists()
    monkeypatch.undo()
    path.touch()  # another mtime: probed again, and fine
    assert cli("lookup", path, "--altitude", "0", "--airspeed", "400")[0] == 0


def test_damage_in_a_dataset_validation_never_reads_is_found_first(adaptive_2x2, tmp_path, monkeypatch):
    """A flipped byte in /design/lateral/loop_state_wrt passed validation; 'margins' then failed with
    'internal error: OSError: Can't synchronously read data'. The forked read of the whole file
    finds it before any command reads or computes (simulated, as the damage is layout-specific)."""
    from schedgen.schedule import file as schedule_file

    monkeypatch.setenv("SCHEDGEN_PROBE", "1")  # off in the suite (conftest)
    path = tmp_path / "s.h5"
    shutil.copyfile(adaptive_2x2, path)
    problem = "/design/lateral/loop_state_wrt: OSError: Can't synchronously read data (address of object past end)"
    monkeypatch.setattr(schedule_file, "_read_everything", lambda p: problem)
    for args in (("margins", path), ("lookup", path, "--altitude", "0", "--airspeed", "400"), ("plot", path, "-o", tmp_path / "p")):
        code, _, err = cli(*args)
        assert code == USER_ERROR, args
        one_line(err, f"schedule: '{path}' cannot be read (truncated or corrupt?): {problem}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


def test_damage_met_only_by_an_update_is_one_line(adaptive_2x2, tmp_path, monkeypatch):
    """A damaged object header that validation never reads failed 'margins' when it replaced the
    group: 'internal error: KeyError: Couldn't delete link (... possibly corrupted file ...)'."""
    from schedgen.schedule import file as schedule_file

    path = tmp_path / "s.h5"
    shutil.copyfile(adaptive_2x2, path)

    def damaged(*a, **k):
        raise KeyError("Couldn't delete link (datatype has unusually large # of unused bits, possibly corrupted file)")

    monkeypatch.setattr(schedule_file, "write_margins", damaged)
    before = digest(path)
    code, _, err = cli("margins", path)
    assert code == USER_ERROR
    one_line(err, f"schedule: '{path}' cannot be updated (truncated or corrupt?): KeyError", "the file is unchanged")
    assert digest(path) == before


def test_a_dangling_symlink_output_names_its_targets_directory(adaptive_2x2, tmp_path):
    """'-o link.h' with link.h -> nowhere/x.h said "directory '.' does not exist"."""
    (tmp_path / "link.h").symlink_to("nowhere/x.h")
    code, _, err = cli("export-c", adaptive_2x2, "-o", tmp_path / "link.h")
    assert code == USER_ERROR
    one_line(err, "is a symbolic link to 'nowhere/x.h', whose directory", f"{tmp_path / 'nowhere'}' does not exist")


def test_jsbsim_comments_stay_valid_xml():
    """export-jsbsim of 'f16--v2.h5' wrote '<!-- generated by schedgen from f16--v2.h5 ... -->':
    '--' inside a comment is not XML, so JSBSim refused the whole file."""
    import xml.etree.ElementTree as ET

    from schedgen.export.jsbsim import _comment

    root = ET.Element("system")
    root.append(_comment("generated by schedgen from f16--v2.h5: model jsbsim:x-->y\x00, loops a---"))
    text = ET.tostring(root, encoding="unicode")
    back = ET.fromstring(text, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    comment = back[0].text
    assert "--" not in comment and "f16- -v2.h5" in comment and not comment.endswith("-")


def test_a_loop_given_twice_is_used_once(adaptive_2x2, tmp_path):
    """'-l pitch -l pitch' printed the pitch gains twice (lookup) and checked the loop twice (check)."""
    import json

    code, out, _ = cli("lookup", adaptive_2x2, "--altitude", "0", "--airspeed", "400", "-l", "pitch", "-l", "pitch", "--json")
    assert code == 0 and [g["loop"] for g in json.loads(out)["loops"]] == ["pitch"]
    code, _, err = cli("simulate", adaptive_2x2, "--scenario", "s")  # no scenarios stored: said "expected one of []"
    assert code == USER_ERROR
    one_line(err, "simulate: the config has no [[simulate]] tables; nothing to fly")


def test_forged_packed_table_is_damaged(made_chunks):
    """Chunk arrays are packed by dtype and found through meta's ``packed`` table: an entry
    pointing past its member, into a member that does not exist, or of the wrong form is refused
    (after the digest, which a forger can recompute), never read out of bounds."""
    import io
    import json

    from schedgen.run import store

    data = sorted((made_chunks / "made.partial").glob("chunk_*"))[0].read_bytes()
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    head = json.loads(members.pop("meta").tobytes())
    members.pop("sha256")
    key = next(iter(head["packed"]))
    name = head["packed"][key][0]
    for entry, shown in [([name, int(members[name].size), [1]], "does not fit its member"),
                         (["p99", 0, [1]], "does not fit its member"),
                         ([name, -1, [1]], "does not fit its member"),
                         ([name, 0, [-1]], "is not [member, offset, shape]"),
                         ("a0", "is not [member, offset, shape]")]:
        forged = dict(head, packed=dict(head["packed"], **{key: entry}))
        meta = json.dumps(forged).encode()
        buf = io.BytesIO()
        np.savez(buf, meta=np.frombuffer(meta, np.uint8),
                 sha256=np.frombuffer(store._digest(meta, members).encode(), np.uint8), **members)
        with pytest.raises(store.DamagedChunk, match=re.escape(shown)):
            store.loads(buf.getvalue())
    store.loads(data)  # the intact file loads


def _child_outcome(fn, path) -> str:
    """``fn(path)`` in a forked child: 'crash' (a signal), 'error' (it raised or returned a
    problem) or 'ok'."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 0
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
            code = 3 if fn(path) else 0
        except BaseException:  # noqa: BLE001
            code = 3
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    return "crash" if os.WIFSIGNALED(status) else ("error" if os.WEXITSTATUS(status) else "ok")


def _read_high_level(path) -> str:
    """The probe's read as h5py's high-level objects do it (every dataset whole, every attribute
    name, the groups' attribute values): an independent reading of the same file."""
    with h5py.File(path, "r") as f:
        list(f.attrs.items())

        def visit(name, obj):
            list(obj.attrs) if isinstance(obj, h5py.Dataset) else list(obj.attrs.items())
            if isinstance(obj, h5py.Dataset):
                obj[()]
        f.visititems(visit)
    return ""


def test_the_probe_finds_what_a_full_read_meets(adaptive_2x2, tmp_path):
    """The probe reads on h5py's low-level API (0.2 -> 0.13 s for a 600-dataset schedule): on
    damaged copies (one byte flipped in each, 20 places over the file), wherever a full read with
    h5py's high-level objects crashes or fails, the probe's read does too, and it reads an intact
    file without complaint."""
    from schedgen.schedule.file import _read_everything

    data = adaptive_2x2.read_bytes()
    assert _read_everything(adaptive_2x2) == ""
    rng = np.random.default_rng(11)
    met = 0
    for k, pos in enumerate(rng.choice(len(data), 20, replace=False)):
        damaged = bytearray(data)
        damaged[pos] ^= 0x10
        path = tmp_path / f"d{k}.h5"
        path.write_bytes(bytes(damaged))
        oracle = _child_outcome(_read_high_level, path)
        if oracle != "ok":
            met += 1
            assert _child_outcome(_read_everything, path) != "ok", (pos, oracle)
    assert met >= 3  # the flips did damage what a read meets

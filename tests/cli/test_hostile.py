"""Hostile but realistic use (issue 13): no input loses data, runs code, orphans processes or ends
in a traceback. Every case asserts the exit code, a one-line stderr and, where a file was there
before, that it is byte for byte unchanged.

Runs as root in CI: read-only files and directories are refused by their mode bits, so those
cases hold for root too.
"""

from __future__ import annotations

import io
import os
import resource
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import (
    DESIGN_LOOPS,
    F16_2X2,
    ROOT,
    SMALL,
    build_schedule,
    cli,
    digest,
    messages,
    one_line,
)

import schedgen
from schedgen.cli.exit_codes import (
    INTERRUPTED,
    REQUIREMENTS_NOT_MET,
    TERMINATED,
    USAGE_ERROR,
    USER_ERROR,
)
from schedgen.errors import LookupError_, ScheduleFileError
from schedgen.run import pipeline

TINY = F16_2X2 + DESIGN_LOOPS


def subprocess_cli(args, preexec=None, timeout=120, **kw):
    return subprocess.run([sys.executable, "-m", "schedgen.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=preexec, **kw)


@pytest.fixture(scope="module")
def sched(tmp_path_factory):
    """A designed 3 x 4 F-16 schedule with margins (3 holes); tests copy it before changing it."""
    d = tmp_path_factory.mktemp("hostile")
    path = build_schedule(d, SMALL)
    code, out, err = cli("margins", path)
    assert code == 0, err
    return path


@pytest.fixture
def copy(sched, tmp_path):
    def _copy(name="s.h5"):
        dst = tmp_path / name
        shutil.copyfile(sched, dst)
        return dst
    return _copy


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


# ================================================================================ writing files


@pytest.mark.parametrize("kind", ["directory", "fifo", "device"])
def test_never_replaces_a_non_regular_file(tiny, copy, tmp_path, kind):
    target = tmp_path / "target"
    if kind == "directory":
        target.mkdir()
    elif kind == "fifo":
        os.mkfifo(target)
    else:
        try:
            os.mknod(target, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a /dev/null twin
        except (PermissionError, OSError):
            pytest.skip("cannot create a device node here (not root)")
    before = os.stat(target).st_mode
    for args in (("run", tiny, "-o", target, "-q"), ("export-c", copy(), "-o", target)):
        code, _, err = cli(*args)
        assert code == USER_ERROR
        one_line(err, str(target), "not a regular file")
        assert os.stat(target).st_mode == before


def test_never_overwrites_an_input(tiny, copy, tmp_path):
    s = copy()
    cases = [("run", tiny, "-o", tiny, "-q"), ("trim", tiny, "-o", tiny, "-q"), ("export-c", s, "-o", s)]
    hard = tmp_path / "hard.h5"
    os.link(s, hard)
    link = tmp_path / "link.h"
    link.symlink_to(s)
    cases += [("export-c", s, "-o", hard), ("export-c", s, "-o", link)]
    before = {p: digest(p) for p in (tiny, s)}
    for args in cases:
        code, _, err = cli(*args)
        assert code == USER_ERROR, args
        one_line(err, "input", "refusing to overwrite")
    assert {p: digest(p) for p in (tiny, s)} == before


def test_read_only_target_and_directory_are_refused_even_for_root(tiny, copy, tmp_path):
    old = copy("old.h5")
    os.chmod(old, 0o444)
    before = digest(old)
    code, _, err = cli("run", tiny, "-o", old, "-q")
    assert code == USER_ERROR
    one_line(err, "old.h5", "read-only")
    assert digest(old) == before and stat.S_IMODE(os.stat(old).st_mode) == 0o444
    for command in ("design", "margins"):  # an in-place update of a read-only schedule
        code, _, err = cli(command, old)
        assert code == USER_ERROR
        one_line(err, "old.h5", "read-only")
    assert digest(old) == before
    ro_dir = tmp_path / "ro"
    ro_dir.mkdir()
    os.chmod(ro_dir, 0o555)
    try:
        for args in (("export-c", copy(), "-o", ro_dir / "g.h"), ("trim", tiny, "-o", ro_dir / "t.h5", "-q")):
            code, _, err = cli(*args)
            assert code == USER_ERROR
            one_line(err, str(ro_dir), "read-only")
        assert list(ro_dir.iterdir()) == []
    finally:
        os.chmod(ro_dir, 0o755)


def _file_size_limit(limit: int):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def test_full_disk_leaves_the_previous_file_intact(tiny, copy, tmp_path):
    """A file-size limit plays the full disk: the write fails part way (EFBIG as ENOSPC would)."""
    s = copy()
    old = tmp_path / "old.h5"
    shutil.copyfile(s, old)  # an earlier schedule the failed trim must not damage
    header = tmp_path / "gains.h"
    assert cli("export-c", s, "-o", header)[0] == 0
    before = {old: digest(old), header: digest(header)}
    r = subprocess_cli(["trim", tiny, "-o", old, "-q"], preexec=_file_size_limit(20_000))
    assert r.returncode == USER_ERROR, r.stderr
    one_line(r.stderr, "old.h5", "file too large")
    r = subprocess_cli(["export-c", s, "-o", header], preexec=_file_size_limit(2_000))
    assert r.returncode == USER_ERROR, r.stderr
    one_line(r.stderr, "gains.h", "file too large")
    assert {p: digest(p) for p in before} == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temporary left


def test_plot_is_atomic_and_refuses_bad_targets(copy, tmp_path):
    pytest.importorskip("matplotlib")
    s = copy()
    with h5py.File(s, "r+") as f:  # no margin map (the costliest figure): the envelope and gains show it
        del f["margins"]
    out = tmp_path / "png"
    assert cli("plot", s, "-o", out, "--loop", "pitch")[0] == 0
    env = out / "envelope.png"
    before = digest(env)
    r = subprocess_cli(["plot", s, "-o", out, "--loop", "pitch"], preexec=_file_size_limit(1_000))
    assert r.returncode == USER_ERROR, r.stderr
    one_line(r.stderr, "envelope.png")
    assert digest(env) == before and not [p for p in out.iterdir() if p.name.startswith(".")]
    (out / "gains_pitch.png").unlink()
    (out / "gains_pitch.png").mkdir()  # a directory where a PNG goes: refused before any PNG is written
    code, _, err = cli("plot", s, "-o", out, "--loop", "pitch")
    assert code == USER_ERROR
    one_line(err, "gains_pitch.png", "directory")
    assert digest(env) == before


def test_permissions_follow_umask_and_replaced_files_keep_their_mode(tiny, copy, tmp_path):
    old_mask = os.umask(0o027)
    try:
        new = tmp_path / "new.h5"
        assert cli("trim", tiny, "-o", new, "-q")[0] == 0
        assert stat.S_IMODE(os.stat(new).st_mode) == 0o640
        header = tmp_path / "g.h"
        assert cli("export-c", copy(), "-o", header)[0] == 0
        assert stat.S_IMODE(os.stat(header).st_mode) == 0o640
        os.chmod(new, 0o604)
        os.chmod(header, 0o664)
        assert cli("trim", tiny, "-o", new, "-q")[0] == 0
        assert cli("export-c", copy(), "-o", header)[0] == 0
        assert stat.S_IMODE(os.stat(new).st_mode) == 0o604
        assert stat.S_IMODE(os.stat(header).st_mode) == 0o664
    finally:
        os.umask(old_mask)


# ================================================================================ updating in place


def test_margins_with_a_config_without_loops_changes_nothing(copy, tmp_path):
    s = copy()
    no_loops = tmp_path / "noloops.toml"
    no_loops.write_text(SMALL.split("[[design]]")[0])
    before = digest(s)
    code, _, err = cli("margins", s, "--config", no_loops)
    assert code == USER_ERROR
    one_line(err, "no [[design]]", "unchanged")
    code, _, err = cli("design", s, "--config", no_loops)
    assert code == USER_ERROR
    one_line(err, "no [[design]]", "unchanged")
    assert digest(s) == before


def test_a_schedule_without_its_config_is_refused_not_emptied(copy):
    s = copy()
    with h5py.File(s, "r+") as f:
        del f.attrs["config"]
    before = digest(s)
    for command in ("margins", "design"):
        code, _, err = cli(command, s)
        assert code == USER_ERROR
        one_line(err, "no stored configuration", "--config")
    assert digest(s) == before


def test_redesign_replaces_its_loops_and_removes_their_stale_margins(copy, tmp_path):
    s = copy()
    with h5py.File(s) as f:
        lateral_k = f["design/lateral/K_Px"][()]
        lateral_pm = f["margins/lateral/input_pm_deg"][()]
    pitch_only = tmp_path / "pitch.toml"
    pitch_only.write_text(SMALL.split('[[design]]\nname = "lateral"')[0].replace("integral = [10.0]", "integral = [40.0]"))
    code, out, err = cli("design", s, "--config", pitch_only)
    assert code == 0, err
    one_line(err, "removed /margins/pitch", "design this command replaced")
    with h5py.File(s) as f:
        assert sorted(f["design"]) == ["lateral", "pitch"] and list(f["margins"]) == ["lateral"]
        np.testing.assert_array_equal(f["design/lateral/K_Px"][()], lateral_k)
        np.testing.assert_array_equal(f["margins/lateral/input_pm_deg"][()], lateral_pm)
        assert f["margins/lateral"].attrs["design_id"] == f["design/lateral"].attrs["design_id"]
    # margins for pitch alone, with another requirement: lateral's margins no longer match /margins
    other_req = tmp_path / "req.toml"
    other_req.write_text(pitch_only.read_text() + "\n[margins]\nrequirements = { gain_margin_db = 3.0, phase_margin_deg = 30.0 }\n")
    code, out, err = cli("margins", s, "--config", other_req)
    assert code == 0, err
    one_line(err, "removed /margins/lateral", "another [margins] section")
    with h5py.File(s) as f:
        assert list(f["margins"]) == ["pitch"] and f["margins"].attrs["gain_margin_requirement_db"] == 3.0


def test_designs_of_another_envelope_are_refused_by_readers_and_removed_by_design(copy, tmp_path):
    s = copy()
    with h5py.File(s, "r+") as f:  # as if /trim and /linear had been rewritten under the designs
        f.attrs["config_sha256"] = "0" * 64
    code, _, err = cli("lookup", s, "--altitude", "10000", "--airspeed", "400")
    assert code == USER_ERROR
    one_line(err, "/design/", "another envelope", "run 'schedgen design' again")
    only_pitch = tmp_path / "p.toml"
    only_pitch.write_text(SMALL.split('[[design]]\nname = "lateral"')[0])
    code, _, err = cli("design", s, "--config", only_pitch)
    assert code == 0
    assert "removed /design/lateral" in err and "Traceback" not in err
    with h5py.File(s) as f:
        assert list(f["design"]) == ["pitch"] and "margins" not in f
    assert cli("lookup", s, "--altitude", "10000", "--airspeed", "400", "--loop", "pitch")[0] == 0


def test_in_place_update_while_a_reader_holds_the_file(copy):
    s = copy()
    with h5py.File(s, "r") as reader:  # e.g. a lookup service: the update must neither block nor corrupt it
        code, _, err = cli("margins", s)
        assert code == 0, err
        assert reader["design/pitch/K_I"].shape[:2] == (3, 4)
    assert schedgen.open_schedule(s).loops == ("pitch", "lateral")


def test_stale_margins_are_refused_by_plot_and_replaced_by_margins(copy, tmp_path):
    pytest.importorskip("matplotlib")
    s = copy()
    with h5py.File(s, "r+") as f:  # as another tool would leave it: new gains, old margins
        f["design/pitch"].attrs["design_id"] = "another design"
    code, _, err = cli("plot", s, "-o", tmp_path / "png")
    assert code == USER_ERROR
    one_line(err, "/margins/pitch", "another design")
    assert not (tmp_path / "png").exists()
    assert cli("margins", s)[0] == 0
    with h5py.File(s) as f:
        assert f["margins/pitch"].attrs["design_id"] == "another design"


# ================================================================================ tampered schedules


def _delete(f, name):
    del f[name]


def _reshape(f, name):
    data = f[name][()]
    del f[name]
    f[name] = data[..., :1]


def _nan_at_designed(f, name):
    d = f[name][()]
    k = tuple(int(i) for i in np.argwhere(f["design/pitch/designed"][()] == 1)[0])
    d[k] = np.nan
    f[name][...] = d


def _designed_at_hole(f, name):
    d = f[name][()]
    d[f["trim/feasible"][()] == 0] = 1
    f[name][...] = d


def _reverse(f, name):
    f[name][...] = f[name][()][::-1]


def _shuffle(f, name):
    v = f[name][()]
    f[name][...] = v[[0, 2, 1, 3]]


TAMPER = [
    ("missing dataset", _delete, "design/pitch/K_Px", "/design/pitch/K_Px"),
    ("mis-shaped dataset", _reshape, "design/lateral/K_I", "/design/lateral/K_I"),
    ("missing trim flags", _delete, "trim/feasible", "/trim/feasible"),
    ("NaN gain at a designed node", _nan_at_designed, "design/pitch/K_I", "/design/pitch/K_I"),
    ("designed at a hole", _designed_at_hole, "design/lateral/designed", "/design/lateral/designed"),
    ("descending axis", _reverse, "airspeed", "/airspeed"),
    ("non-monotonic axis", _shuffle, "airspeed", "/airspeed"),
]
COMMANDS = [
    ("lookup", ["--altitude", "10000", "--airspeed", "400"]), ("export-c", ["-o", "{out}/g.h"]),
    ("check", []), ("design", []), ("margins", []), ("plot", ["-o", "{out}/png"]),
]


@pytest.mark.parametrize("label, tamper, name, shown", TAMPER, ids=[t[0] for t in TAMPER])
def test_tampered_schedule_is_refused_by_every_command(copy, tmp_path, label, tamper, name, shown):
    s = copy()
    with h5py.File(s, "r+") as f:
        tamper(f, name)
    before = digest(s)
    for command, extra in COMMANDS:
        code, _, err = cli(command, s, *[e.format(out=tmp_path) for e in extra])
        assert code == USER_ERROR, (command, err)
        one_line(err, shown)
    with pytest.raises(ScheduleFileError, match=shown.replace("/", "/")):
        schedgen.open_schedule(s)
    assert digest(s) == before
    assert not (tmp_path / "g.h").exists()


def test_stage_datasets_missing_are_refused_by_the_stages(copy, tmp_path):
    s = copy()
    with h5py.File(s, "r+") as f:
        del f["design/pitch/A_p"]  # the margins stage analyses the stored plant
    before = digest(s)
    for command, extra in (("margins", []), ("design", []), ("plot", ["-o", tmp_path / "png"])):
        code, _, err = cli(command, s, *extra)
        assert code == USER_ERROR
        one_line(err, "/design/pitch/A_p", "missing")
    code, out, _ = cli("lookup", s, "--altitude", "10000", "--airspeed", "400")
    assert code == 0 and "K_I" in out  # a lookup needs only the gains
    assert digest(s) == before


# ================================================================================ resume store


def _partial_with_chunks(cfg, out, n=None):
    """Leave finished chunks in out's resume store, as an interrupted run would."""
    from schedgen.run.chunks import STAGES, plan_chunks
    from schedgen.run.parallel import ChunkStore, execute, work_tag

    chunks = plan_chunks(cfg, 2)
    store = ChunkStore(pipeline.partial_directory(out), work_tag(cfg, STAGES, 2))
    execute(cfg, chunks[: n or len(chunks)], STAGES, store=store)
    return sorted(pipeline.partial_directory(out).glob("chunk_*"))


def test_no_pickle_anywhere_schedgen_reads_back(tiny, tmp_path):
    sources = [p for p in (ROOT / "schedgen").rglob("*.py")]
    assert not [p for p in sources if "import pickle" in p.read_text() or "pickle.load" in p.read_text()]
    out = tmp_path / "o.h5"
    marker = tmp_path / "pwned"
    partial = pipeline.partial_directory(out)
    partial.mkdir()

    class Evil:
        def __reduce__(self):
            return (Path.touch, (marker,))

    import pickle  # only to craft the attack file

    for name in ("chunk_000000.npz", "chunk_000000.pkl"):
        (partial / name).write_bytes(pickle.dumps({"version": 1, "tag": "x", "result": Evil()}))
    code, out_text, err = cli("run", tiny, "-o", out, "--resume", "-j", "1", "--chunk-points", "2")
    assert code == 0, err
    one_line(messages(err), "damaged chunk file", "recomputed")
    assert not marker.exists() and out.exists()


@pytest.mark.parametrize("damage", ["flip one byte", "garbage", "truncate"])
def test_corrupt_chunk_is_detected_and_recomputed(tiny, tmp_path, damage):
    cfg = pipeline.load_config(tiny)
    ref = tmp_path / "ref.h5"
    pipeline.run(cfg, ref, chunk_points=2)
    out = tmp_path / "o.h5"
    files = _partial_with_chunks(cfg, out)
    data = bytearray(files[0].read_bytes())
    if damage == "flip one byte":  # in the middle of the largest member's stored bytes
        import zipfile

        info = max(zipfile.ZipFile(io.BytesIO(bytes(data))).infolist(), key=lambda i: i.file_size)
        off = info.header_offset
        start = off + 30 + int.from_bytes(data[off + 26 : off + 28], "little") + int.from_bytes(data[off + 28 : off + 30], "little")
        data[start + info.file_size // 2] ^= 0x01
    elif damage == "garbage":
        data = bytearray(os.urandom(len(data)))
    else:
        data = data[: len(data) // 3]
    files[0].write_bytes(bytes(data))
    code, out_text, err = cli("run", tiny, "-o", out, "--resume", "-j", "1", "--chunk-points", "2")
    assert code == 0, err
    one_line(messages(err), "1 damaged chunk file", files[0].name)
    assert f"{len(files) - 1} resumed" in out_text
    with h5py.File(ref) as a, h5py.File(out) as b:
        for k in ("trim/x", "design/pitch/K_I", "design/lateral/K_Px", "margins/lateral/input_pm_deg"):
            np.testing.assert_array_equal(a[k][()], b[k][()], err_msg=k)


def test_edited_user_model_or_version_never_resumes_old_chunks(tmp_path, monkeypatch):
    model = tmp_path / "light.py"
    model.write_text((ROOT / "configs" / "example_user_model.py").read_text())
    cfg_path = tmp_path / "c.toml"
    cfg_path.write_text('[model]\nname = "light.py:build"\nparameters = { mass = 1100.0 }\n'
                        '[grid]\naltitude = [0.0, 1000.0]\nairspeed = [35.0, 50.0]\n')
    cfg = pipeline.load_config(cfg_path)
    from schedgen.run import store
    from schedgen.run.chunks import STAGES

    tag = store.work_tag(cfg, STAGES, 2)
    out = tmp_path / "o.h5"
    files = _partial_with_chunks(cfg, out)
    model.write_text(model.read_text() + "\n# edited after the interruption\n")
    assert store.work_tag(cfg, STAGES, 2) != tag
    code, out_text, err = cli("run", cfg_path, "-o", out, "--resume", "-j", "1", "--chunk-points", "2")
    assert code == 0, err
    one_line(messages(err), f"{len(files)} chunk file(s)", "other work")
    assert "resumed" not in out_text
    monkeypatch.setattr(store, "__version__", "999.0")
    assert store.work_tag(cfg, STAGES, 2) != tag


# ================================================================================ processes and signals


SLOW = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = { start = 0.0, stop = 40000.0, num = 120 }
airspeed = { start = 150.0, stop = 900.0, num = 40 }
""" + DESIGN_LOOPS


def _start_slow_run(tmp_path, workers="2"):
    cfg = tmp_path / "slow.toml"
    cfg.write_text(SLOW)
    out = tmp_path / "slow.h5"
    cmd = [sys.executable, "-m", "schedgen.cli", "run", str(cfg), "-o", str(out), "-q", "-j", workers, "--chunk-points", "40"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    partial = pipeline.partial_directory(out)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None and len(list(partial.glob("chunk_*.npz"))) < 2:
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.fail(f"the run ended before it could be interrupted: {proc.stderr.read()}")
    return proc, cmd, out, partial


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie counts as gone
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, TERMINATED), (signal.SIGINT, INTERRUPTED)], ids=["SIGTERM", "SIGINT"])
def test_sigterm_and_ctrl_c_keep_finished_chunks(tmp_path, sig, code):
    proc, cmd, out, partial = _start_slow_run(tmp_path)
    try:
        workers = _children(proc.pid)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    one_line(err, "interrupted", "--resume")
    assert len(list(partial.glob("chunk_*.npz"))) >= 2 and not out.exists()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)


def test_workers_exit_when_the_parent_is_killed(tmp_path):
    proc, _, _, _ = _start_slow_run(tmp_path)
    workers = _children(proc.pid)
    assert workers
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.1)
    leftover = [p for p in workers if _alive(p)]
    for p in leftover:  # never leave them behind, even when the test fails
        os.kill(p, signal.SIGKILL)
    assert not leftover


@pytest.mark.parametrize("body, shown", [
    ("import sys\nsys.exit(3)\n", "sys.exit(3)"),
    ("raise SystemExit('bye')\n", "sys.exit('bye')"),
    ("raise KeyboardInterrupt\n", "KeyboardInterrupt"),
    ("def build(**kw):\n    raise SystemExit(2)\n", "sys.exit(2)"),
], ids=["sys.exit(3)", "SystemExit", "KeyboardInterrupt", "SystemExit-in-factory"])
def test_user_model_exiting_at_import_is_one_line_exit_1(tmp_path, body, shown):
    (tmp_path / "m.py").write_text(body)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[model]\nname = "m.py:build"\n[grid]\naltitude = [0.0]\nairspeed = [50.0]\n')
    for command in ("run", "trim"):
        code, _, err = cli(command, cfg, "-o", tmp_path / "o.h5", "-q")
        assert code == USER_ERROR
        one_line(err, "model", shown)


@pytest.mark.parametrize("name", ["os:abort", "pdb:set_trace", "builtins:input", "json:dumps"])
def test_model_reference_to_a_non_factory_is_refused_not_called(tmp_path, name):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[model]\nname = "{name}"\n[grid]\naltitude = [0.0]\nairspeed = [50.0]\n')
    code, _, err = cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, "model.name", "not a model factory")


# ================================================================================ limits and noise


@pytest.mark.parametrize("grid, shown", [
    ("altitude = { start = 0.0, stop = 40000.0, num = 1000000000000 }", "at most 10,000,000"),
    ("altitude = { start = 0.0, stop = 40000.0, num = 9223372036854775807 }", "at most 10,000,000"),
    ("altitude = { start = 0.0, stop = 40000.0, num = 10000000 }\nxcg = [0.3, 0.32, 0.35, 0.37, 0.4]", "100,000,000 points"),
    ("altitude = { start = 0.0, stop = 40000.0, num = 5000 }\nxcg = { start = 0.3, stop = 0.4, num = 500 }", "--max-points"),
])
def test_huge_grids_are_refused_before_any_work(tmp_path, grid, shown):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[model]\nname = "f16"\n[grid]\n{grid}\nairspeed = [400.0, 500.0]\n')
    t0 = time.perf_counter()
    code, _, err = cli("run", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    line = one_line(err, shown)
    assert time.perf_counter() - t0 < 20
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "o.h5.partial").exists()
    if "points" in shown or "max-points" in shown:
        assert "on disk" in line and "about" in line


def test_max_points_is_an_explicit_override(tiny, tmp_path):
    code, _, err = cli("run", tiny, "-o", tmp_path / "o.h5", "-q", "--max-points", "3")
    assert code == USER_ERROR
    one_line(err, "4 points", "limit of 3", "--max-points 4")
    code, _, err = cli("trim", tiny, "-o", tmp_path / "o.h5", "-q", "--max-points", "3")
    assert code == USER_ERROR
    assert cli("run", tiny, "-o", tmp_path / "o.h5", "-q", "--max-points", "4")[0] == 0


def test_solver_warnings_never_flood_stderr(tmp_path):
    cfg = tmp_path / "steep.toml"
    cfg.write_text('[model]\nname = "f16"\n[grid]\naltitude = [0.0, 30000.0]\nairspeed = [200.0]\n'
                   '[condition]\nflight_path_angle = 89.9\n')
    for command in ("run", "trim"):
        code, out, err = cli(command, cfg, "-o", tmp_path / "o.h5", "-j", "1")
        assert code == 0, err
        assert len(messages(err).splitlines()) <= 1, err[:2000]
        assert "points feasible" in out


@pytest.mark.parametrize("old, new, field", [
    ("[[design]]", '[margins.actuators]\nelevator = { type = "first_order", time_constant = 1e-300 }\n[[design]]',
     "margins.actuators.elevator.time_constant"),
    ("[[design]]", '[margins.delays]\nelevator = 1e300\n[[design]]', "margins.delays.elevator"),
    ("time_constants = [0.5] }", "time_constants = [1e-300] }", "reference_model.time_constants[0]"),
    ("integral = [10.0]", "integral = [1e300]", "design[0].weights.integral"),
    ("flight_path_angle = 0.0", "flight_path_angle = 0.0\n[trim]\ntolerance = 1e300", "trim.tolerance"),
])
def test_absurd_but_finite_values_are_refused(tmp_path, old, new, field):
    cfg = tmp_path / "c.toml"
    text = SMALL.replace(old, new, 1)
    if "[margins" in new:  # tables after [[design]] would belong to it: put margins at the end
        text = SMALL + new.replace("[[design]]", "")
    assert text != SMALL
    cfg.write_text(text)
    code, _, err = cli("run", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR, err
    one_line(err, field)


def test_extra_axis_values_outside_the_parameter_range(tmp_path):
    for values, shown in (("[0.3, 2.0]", "value 2 is not accepted"), ("[-1.0, 0.3]", "value -1 is not accepted")):
        cfg = tmp_path / "c.toml"
        cfg.write_text(f'[model]\nname = "f16"\n[grid]\naltitude = [0.0]\nairspeed = [400.0]\nxcg = {values}\n')
        code, _, err = cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")
        assert code == USER_ERROR
        line = one_line(err, "grid.xcg", shown, "outside [0, 1]")
        assert "unknown key" not in line
    cfg.write_text('[model]\nname = "f16"\n[grid]\naltitude = [0.0]\nairspeed = [400.0]\nmass = [1.0]\n')
    one_line(cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")[2], "grid.mass", "unknown key")


@pytest.mark.parametrize("address", ["garbage", "tcp://", "inproc://nothing"])
def test_bad_scheduler_address_is_one_line(tiny, tmp_path, address):
    pytest.importorskip("dask.distributed")
    code, _, err = cli("run", tiny, "-o", tmp_path / "o.h5", "-q", "--scheduler", address)
    assert code == USER_ERROR
    one_line(err, "--scheduler", address)


# ================================================================================ consumers


@pytest.mark.parametrize("value", [1 + 2j, None, object(), "5000", True, [1.0, None], np.array([1 + 0j])],
                         ids=["complex", "None", "object", "str", "bool", "list-with-None", "complex-array"])
def test_python_lookup_rejects_non_real_queries(sched, value):
    s = schedgen.open_schedule(sched)
    with pytest.raises(LookupError_, match="altitude .*expected a real number"):
        s.lookup("pitch", altitude=value, airspeed=400.0)
    with pytest.raises(LookupError_):
        s.lookup(None, altitude=1.0, airspeed=400.0)  # type: ignore[arg-type]
    with pytest.raises(ScheduleFileError):
        schedgen.open_schedule(None)  # type: ignore[arg-type]


C_MAIN = r"""
#include <stdio.h>
#include "gains.h"
int main(void) {
    double q[4][2] = {{10000.0, 400.0}, {0.0/0.0, 400.0}, {10000.0, 1.0/0.0}, {-1.0/0.0, 400.0}};
    double K_I[1], K_Px[2];
    int i;
    for (i = 0; i < 4; ++i) {
        int r = schedgen_pitch_lookup(q[i][0], q[i][1], K_I, K_Px, NULL, NULL, NULL, NULL);
        printf("%d %d %d\n", r, K_I[0] != K_I[0], K_Px[1] != K_Px[1]);
    }
    return 0;
}
"""


def test_c_lookup_returns_an_error_code_for_nan_and_inf(copy, tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    assert cli("export-c", copy(), "-o", tmp_path / "gains.h")[0] == 0
    (tmp_path / "main.c").write_text(C_MAIN)
    r = subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-Wno-div-by-zero", "-o", str(tmp_path / "m"),
                        str(tmp_path / "main.c")], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = [line.split() for line in subprocess.run([str(tmp_path / "m")], capture_output=True, text=True,
                                                     check=True).stdout.splitlines()]
    assert rows[0] == ["0", "0", "0"]  # an ordinary query: ok, finite gains
    assert rows[1:] == [["-1", "1", "1"]] * 3  # NaN, +inf, -inf: the error code and NaN outputs
    assert "#define SCHEDGEN_LOOKUP_BAD_QUERY (-1)" in (tmp_path / "gains.h").read_text()


# ================================================================================ exit codes


def test_exit_code_policy(tiny, copy, tmp_path, monkeypatch):
    assert cli("run", tiny, "--bogus")[0] == USAGE_ERROR
    assert cli("lookup")[0] == USAGE_ERROR
    slow = tmp_path / "slow_act.toml"
    slow.write_text(TINY + '\n[margins.actuators]\nelevator = { type = "first_order", time_constant = 0.8 }\n')
    code, out, err = cli("run", slow, "-o", tmp_path / "a.h5")
    assert code == 0 and "failed requirements" in out  # without --strict a requirement miss is reported, not an error
    code, out, err = cli("run", slow, "-o", tmp_path / "b.h5", "-q", "--strict")
    assert code == REQUIREMENTS_NOT_MET
    one_line(err, "strict", "miss the margin requirement")
    assert (tmp_path / "b.h5").exists()  # the file is written; the exit code says it is not good enough
    code, _, err = cli("margins", tmp_path / "b.h5", "--strict")
    assert code == REQUIREMENTS_NOT_MET
    assert cli("run", tiny, "-o", tmp_path / "c.h5", "-q", "--strict")[0] == 0
    # a chunk failing unexpectedly (a user model's evaluation, say): one line, exit 1
    from schedgen.run import chunks

    monkeypatch.setattr(chunks, "trim_grid", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("model blew up\nat x")))
    code, _, err = cli("run", tiny, "-o", tmp_path / "d.h5", "-q", "-j", "1")
    assert code == USER_ERROR
    one_line(err, "computing a chunk failed", "RuntimeError: model blew up at x")
    # an unexpected exception is still one line, exit 1
    monkeypatch.setattr(pipeline, "design_envelope", lambda *a, **k: 1 / 0)
    code, _, err = cli("design", copy())
    assert code == USER_ERROR
    one_line(err, "internal error", "ZeroDivisionError")


# ================================================================================ found beyond the issue


def test_config_that_is_a_fifo_or_directory_does_not_hang(tmp_path):
    fifo = tmp_path / "c.toml"
    os.mkfifo(fifo)
    r = subprocess_cli(["run", fifo, "-o", tmp_path / "o.h5", "-q"], timeout=60)  # used to block forever
    assert r.returncode == USER_ERROR
    one_line(r.stderr, "c.toml", "not a regular file")
    code, _, err = cli("trim", tmp_path, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, "is a directory")


def test_export_c_identifier_collisions_are_refused(copy, tmp_path):
    s = copy()
    with h5py.File(s, "r+") as f:
        f.copy(f["design/pitch"], f["design"], name="Pitch")  # 'pitch' and 'Pitch': one C macro prefix
    code, _, err = cli("export-c", s, "-o", tmp_path / "g.h")
    assert code == USER_ERROR
    one_line(err, "'pitch' and 'Pitch'", "C identifier")
    assert not (tmp_path / "g.h").exists()
    assert cli("export-c", s, "-o", tmp_path / "g.h", "--loop", "pitch")[0] == 0


def test_absurd_worker_count_is_a_usage_error(tiny, tmp_path):
    code, _, err = cli("run", tiny, "-o", tmp_path / "o.h5", "-q", "-j", "100000")
    assert code == USAGE_ERROR and "Traceback" not in err
    assert not (tmp_path / "o.h5").exists()


def test_blocked_resume_store_fails_before_any_work(tiny, tmp_path):
    out = tmp_path / "o.h5"
    partial = pipeline.partial_directory(out)
    partial.write_text("not a directory")
    code, _, err = cli("run", tiny, "-o", out, "-q", "--resume")
    assert code == USER_ERROR
    one_line(err, "o.h5.partial", "not a directory")
    partial.unlink()
    partial.mkdir()
    os.chmod(partial, 0o555)
    try:
        t0 = time.perf_counter()
        code, _, err = cli("run", tiny, "-o", out, "-q", "--resume")
        assert code == USER_ERROR and time.perf_counter() - t0 < 5
        one_line(err, "o.h5.partial", "read-only")
    finally:
        os.chmod(partial, 0o755)
    assert not out.exists()


def test_lookup_filled_hole_is_a_note_not_a_warning_on_stderr(copy):
    for extra in ([], ["--json"]):
        code, out, err = cli("lookup", copy(), "--loop", "pitch", "--altitude", "40000", "--airspeed", "150",
                             "--holes", "nearest", *extra)
        assert code == 0 and err == ""
        assert "filled" in out


def test_lookup_axis_given_twice(copy):
    code, _, err = cli("lookup", copy(), "--altitude", "1000", "--airspeed", "400", "--at", "airspeed=500")
    assert code == USER_ERROR
    one_line(err, "airspeed given twice")
    code, _, err = cli("lookup", copy(), "--at", "altitude=1000", "--at", "altitude=2000", "--airspeed", "400")
    assert code == USER_ERROR
    one_line(err, "altitude given twice")


def test_pathological_toml_is_one_line(tmp_path):
    cfg = tmp_path / "deep.toml"
    cfg.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    code, _, err = cli("run", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, "not valid TOML", "nested too deeply")
    cfg.write_bytes(b"\xff\xfe[model]\n")
    code, _, err = cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, "not a UTF-8 text file")

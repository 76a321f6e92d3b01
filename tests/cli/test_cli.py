"""The CLI on good and bad input: exit codes, one-line messages naming the field, no traceback."""

import h5py
import pytest
from conftest import ROOT, SMALL_F16
from typer.testing import CliRunner

from schedgen import __version__
from schedgen.cli import app

runner = CliRunner()


def run(*args):
    result = runner.invoke(app, [str(a) for a in args])
    return result, result.output  # click >= 8.2 mixes stderr into output


def test_version_and_help():
    result, out = run("--version")
    assert result.exit_code == 0 and __version__ in out
    result, out = run("--help")
    assert result.exit_code == 0 and "trim" in out


def test_calling_the_app_with_one_command_builds_only_it(capsys, monkeypatch):
    """``schedgen run ...`` builds only the run command (the rest costs ~20 ms per call); its
    help and a misspelt command read as with the whole group built (CliRunner builds it all)."""
    import typer.main

    built = []
    real = typer.main.get_command_from_info
    monkeypatch.setattr(typer.main, "get_command_from_info", lambda *a, **k: built.append(1) or real(*a, **k))
    for args in (["run", "--help"], ["rnu"]):
        built.clear()
        with pytest.raises(SystemExit) as exc:
            app(args, prog_name="schedgen")
        direct, n_built = capsys.readouterr(), len(built)
        result, out = run(*args)
        # (the same words: the line width of help text follows the terminal, not CliRunner's)
        assert exc.value.code == result.exit_code and (direct.out + direct.err).split() == out.split()
        assert n_built == (1 if args[0] == "run" else len(app.registered_commands))
    assert len(app.registered_commands) == 12  # restored after each call


def test_trim_good_config(write_config, tmp_path):
    cfg = write_config(SMALL_F16)
    out_file = tmp_path / "f16.h5"
    result, out = run("trim", cfg, "-o", out_file)
    assert result.exit_code == 0, out
    assert "points feasible" in out
    with h5py.File(out_file) as f:
        assert f["trim/feasible"].shape == (3, 3)


BAD = [
    ("unknown top-level key", SMALL_F16 + "\n[bogus]\nx = 1\n", "bogus: unknown key"),
    ("unknown key in grid axis", SMALL_F16.replace("num", "num").replace("[0.0, 20000.0, 40000.0]", "{ start = 0.0, stop = 1.0, count = 3 }"), "grid.altitude.count: unknown key"),
    ("wrong type", SMALL_F16.replace('flight_path_angle = 0.0', 'flight_path_angle = "level"'), "condition.flight_path_angle: got 'level', expected a finite number"),
    ("empty axis", SMALL_F16.replace("[150.0, 400.0, 700.0]", "[]"), "grid.airspeed: got an empty list"),
    ("unsorted axis", SMALL_F16.replace("[150.0, 400.0, 700.0]", "[400.0, 150.0]"), "grid.airspeed: values [400.0, 150.0] are not strictly increasing"),
    ("negative airspeed", SMALL_F16.replace("[150.0, 400.0, 700.0]", "[-100.0, 150.0]"), "grid.airspeed: values [-100.0, 150.0] must all be > 0"),
    ("unknown model", SMALL_F16.replace('name = "f16"', 'name = "f22"'), "model.name: unknown model 'f22'; expected one of ['aerosonde', 'f16']"),
    ("unknown parameter", SMALL_F16.replace("xcg = 0.35", "cg = 0.35"), "model.parameters: unknown parameter(s) ['cg']"),
    ("not TOML", "[model\nname=", "config: not valid TOML"),
    ("missing grid", '[model]\nname = "f16"\n', "grid: missing; this field is required"),
    ("turn and pull-up", SMALL_F16 + "turn_rate = 0.1\npitch_rate = 0.1\n", "condition.pitch_rate"),
]


@pytest.mark.parametrize("label, text, message", BAD, ids=[b[0] for b in BAD])
def test_bad_config_one_line_error(write_config, tmp_path, label, text, message):
    cfg = write_config(text)
    out_file = tmp_path / "out.h5"
    result, out = run("trim", cfg, "-o", out_file)
    assert result.exit_code == 1, out
    assert message in out
    assert "Traceback" not in out and out.strip().count("\n") == 0
    assert not out_file.exists()


def test_missing_config_file(tmp_path):
    result, out = run("trim", tmp_path / "nope.toml", "-o", tmp_path / "o.h5")
    assert result.exit_code == 1 and "cannot read" in out


def test_unwritable_output(write_config, tmp_path):
    cfg = write_config(SMALL_F16)
    result, out = run("trim", cfg, "-o", tmp_path / "no" / "such" / "dir" / "o.h5", "--quiet")
    assert result.exit_code == 1 and "output: directory" in out and "does not exist" in out


USER_MODEL_BROKEN_IMPORT = "raise ImportError('numpy too old for this model')\n"
USER_MODEL_WRONG_SHAPE = '''
import casadi as ca
import numpy as np
from schedgen.models import Model, TrimFormulation
def build():
    x = ca.SX.sym("x", 2); u = ca.SX.sym("u", 1); z = ca.SX.sym("z", 1); c = ca.SX.sym("c", 5)
    return Model(name="bad", states=["a", "b"], inputs=["d"], outputs=[], units={"a": "1", "b": "1", "d": "1"},
                 dynamics=ca.Function("f", [x, u], [ca.vertcat(x[0], x[1], u)]),
                 output_function=ca.Function("h", [x, u], [ca.SX(0, 1)]), input_limits={"d": (-1, 1)}, validity={},
                 trim=TrimFormulation(free=["d"], build=ca.Function("b", [z, c], [ca.vertcat(z, z), z]),
                                      residuals=["a"], guess=np.zeros(1), lower=-np.ones(1), upper=np.ones(1)))
'''


@pytest.mark.parametrize(
    "source, message",
    [(USER_MODEL_BROKEN_IMPORT, "importing"), (USER_MODEL_WRONG_SHAPE, "dynamics has shapes"), (None, "does not exist")],
    ids=["import-fails", "wrong-shape", "missing-file"],
)
def test_bad_user_model(write_config, tmp_path, source, message):
    if source is not None:
        (tmp_path / "mymodel.py").write_text(source)
    cfg = write_config(SMALL_F16.replace('name = "f16"', 'name = "mymodel.py:build"').replace("parameters = { xcg = 0.35 }", ""))
    result, out = run("trim", cfg, "-o", tmp_path / "o.h5")
    assert result.exit_code == 1, out
    assert message in out and "Traceback" not in out


def test_user_model_from_config_directory(tmp_path, write_config):
    example = (ROOT / "configs" / "example_user_model.py").read_text()
    (tmp_path / "light.py").write_text(example)
    cfg = write_config('[model]\nname = "light.py:build"\nparameters = { mass = 1100.0 }\n'
                       '[grid]\naltitude = [0.0, 1000.0]\nairspeed = [35.0, 50.0]\n')
    result, out = run("trim", cfg, "-o", tmp_path / "o.h5")
    assert result.exit_code == 0, out
    assert "4/4 points feasible" in out


def test_process_exit_runs_exit_handlers_and_keeps_the_status(tmp_path):
    """The CLI process ends without the interpreter's teardown (exit_codes.exit_now): exit
    handlers still run, output is all there, the status is the command's; with another thread
    still running it exits as usual (the thread finishes)."""
    import subprocess
    import sys

    marker = tmp_path / "thread.txt"
    code = ("import atexit, sys, threading, time\n"
            "atexit.register(lambda: print('exit handler ran', file=sys.stderr))\n"

            "if sys.argv[1] == 'thread':\n"
            f"    threading.Thread(target=lambda: (time.sleep(0.3), open({str(marker)!r}, 'w').write('done'))).start()\n"
            "sys.argv = ['schedgen', *sys.argv[2:]]\n"
            "from schedgen.cli import app\n"
            "app()\n")
    for mode, args, status, out in (("plain", ["--version"], 0, f"schedgen {__version__}"),
                                    ("plain", ["run"], 2, ""), ("thread", ["--version"], 0, "schedgen")):
        done = subprocess.run([sys.executable, "-c", code, mode, *args], capture_output=True, text=True)
        assert done.returncode == status and out in done.stdout and "exit handler ran" in done.stderr, done
    assert marker.read_text() == "done"

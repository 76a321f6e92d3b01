"""Third hostile-input sweep: one lean test per failure class found (and the leftovers of the
second). Every case asserts the exit code and a one-line stderr naming the field or dataset; file
cases also that nothing was written or the file is unchanged.
"""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
from conftest import ADAPTIVE_2X2, DESIGN_LOOPS, F16_2X2, cli, digest, one_line

import schedgen
from schedgen.cli.exit_codes import USAGE_ERROR, USER_ERROR
from schedgen.config import parse_config
from schedgen.errors import ConfigError, ScheduleFileError

# 2 x 2 F-16, the pitch loop and an adaptive (observer) lateral loop
CONFIG = ADAPTIVE_2X2


@pytest.fixture(scope="module")
def sched(adaptive_2x2):
    return adaptive_2x2  # built once for both sweeps (tests/conftest.py)


@pytest.fixture
def copy(sched, tmp_path):
    dst = tmp_path / "s.h5"
    shutil.copyfile(sched, dst)
    return dst


# ================================================================================ leftovers of the second sweep


@pytest.mark.parametrize("condition, field, shown", [
    ("turn_rate = 17453.3", "condition.turn_rate", "load factor of 2.17e+05 g"),  # 1e6 deg/s given as rad/s
    ("pitch_rate = 10.0", "condition.pitch_rate", "at most 100 g"),
    ("pitch_rate = -10.0", "condition.pitch_rate", "at most 100 g"),  # a push-over is bounded too
])
def test_untrimmable_condition_rates_are_refused(tmp_path, condition, field, shown):
    """Every point was trimmed, then infeasible (rudder at limit, residual 1e6): refused at parse."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(F16_2X2 + f"[condition]\n{condition}\n")
    code, _, err = cli("trim", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, field, shown, "slowest grid airspeed 400 ft/s")
    assert not (tmp_path / "o.h5").exists()


def test_hard_conditions_are_still_accepted():
    # a 9 g turn at 400 ft/s (0.72 rad/s), a 5 g pull-up, and a near-vertical climb: an aircraft
    # with thrust over weight trims at 89.9 deg (the example user model at 200 kg does)
    for condition in ("turn_rate = 0.72", "pitch_rate = 0.32", "flight_path_angle = 89.9\nturn_rate = 10.0"):
        cfg = parse_config(F16_2X2 + f"[condition]\n{condition}\n")
        assert cfg.condition.turn_rate or cfg.condition.pitch_rate
    # the bound is in g of the model's own unit: 100 g at 40 m/s is 24.5 rad/s
    with pytest.raises(ConfigError, match="at most 100 g"):
        parse_config('[model]\nname = "aerosonde"\n[grid]\naltitude = [0.0]\nairspeed = [40.0]\n[condition]\nturn_rate = 25.0\n')
    parse_config('[model]\nname = "aerosonde"\n[grid]\naltitude = [0.0]\nairspeed = [40.0]\n[condition]\nturn_rate = 24.0\n')


GAIN = [("design/pitch/K_Px", "/design/pitch/K_Px"), ("design/lateral/u_trim", "/design/lateral/u_trim"), ("trim/u", "/trim/u"),
        ("design/pitch/A_ref", "/design/pitch/A_ref"), ("design/lateral/adaptive/theta_max", "/adaptive/theta_max")]


@pytest.mark.parametrize("name, shown", GAIN, ids=[g[0] for g in GAIN])
def test_absurd_finite_gains_are_refused_by_every_reader(copy, tmp_path, name, shown):
    """1e300 at a designed node was served by lookup, export-c and check."""
    with h5py.File(copy, "r+") as f:
        d = f[name][()]
        d[1, 0] = 1e300
        f[name][...] = d
    before = digest(copy)
    for args in (("lookup", copy, "--altitude", "0", "--airspeed", "400"), ("export-c", copy, "-o", tmp_path / "g.h"),
                 ("check", copy)):
        code, _, err = cli(*args)
        assert code == USER_ERROR, (args, err)
        one_line(err, shown, "1e+300", "altitude 20000, airspeed 400", "at most 1e+12")
    with pytest.raises(ScheduleFileError, match="1e\\+300"):
        schedgen.open_schedule(copy)
    assert digest(copy) == before and not (tmp_path / "g.h").exists()


def test_a_design_beyond_the_served_bound_is_not_designed(monkeypatch):
    """The writer keeps to the readers' bound (designed = 0 with the reason, never a file every
    reader refuses). Within the config's own bounds (weights <= 1e12, R > 1e-12) a unit-scaled
    plant's gains stay below sqrt(1e12 / 1e-12) = 1e12, so the bound is shown with a lowered limit."""
    import tomllib

    from schedgen.design import lqr_pi
    from schedgen.design.loops import parse_design

    labels = type("Labels", (), {"states": ["alpha", "q"], "inputs": ["elevator"], "outputs": ["nz"]})
    loop = parse_design(tomllib.loads(DESIGN_LOOPS)["design"][:1], labels)[0]
    plant = (np.array([[[-1.0, 1.0], [0.0, -2.0]]]), np.array([[[0.0], [1.0]]]), np.array([[[1.0, 0.0]]]), np.zeros((1, 1, 1)))
    res = lqr_pi.design_points(*plant, loop)
    assert res.designed[0] == 1 and 5 < np.abs(res.K_Px).max() < 10  # K_Px 8.47, K_I sqrt(10)
    monkeypatch.setattr(lqr_pi, "MAX_TABLE_VALUE", 5.0)
    res = lqr_pi.design_points(*plant, loop)
    assert res.designed[0] == 0 and np.isnan(res.K_Px).all()
    assert res.reason[0].startswith("gain entry of magnitude 8.47 > 5, the largest a schedule holds")


@pytest.mark.parametrize("prefix, shown", [
    ("", "is empty"), ("2fast", "not a C identifier"), ("my-gains", "not a C identifier"), ("gäins", "not a C identifier"),
    ("_x", "not a C identifier"), ("static", "a C keyword"), ("a__b", "'__'"), ("gains_", "ending in '_'"),
    ("x" * 32, "longer than 31"),
])
def test_export_c_prefix_must_be_a_c_identifier(copy, tmp_path, prefix, shown):
    """'' gave '__pitch_lookup' (reserved), '2fast' and 'my-gains' were silently rewritten."""
    code, _, err = cli("export-c", copy, "-o", tmp_path / "g.h", "--prefix", prefix)
    assert code == USAGE_ERROR
    one_line(err, "--prefix", shown)
    assert not (tmp_path / "g.h").exists()
    with pytest.raises(schedgen.errors.LookupError_, match="--prefix"):
        schedgen.export.c.export_c(copy, tmp_path / "g.h", prefix=prefix)


def test_export_c_refuses_any_identifier_defined_twice(copy, tmp_path):
    """A loop 'pitch_lookup' next to 'pitch' is fine; an axis named 'axes' would define <P>_N_AXES
    twice (the header did not compile)."""
    from schedgen.export.c import _check_unique_identifiers

    with pytest.raises(schedgen.errors.LookupError_, match="'SCHEDGEN_N_AXES' would be defined twice"):
        _check_unique_identifiers("#define SCHEDGEN_N_AXES 2\n#define SCHEDGEN_N_AXES 3\n")
    with h5py.File(copy, "r+") as f:
        f.copy(f["design/pitch"], f["design"], name="pitch_lookup")
    code, _, err = cli("export-c", copy, "-o", tmp_path / "g.h")
    assert code == 0, err


def test_loop_names_differing_only_in_case_are_refused_at_parse():
    second = DESIGN_LOOPS.split("[[design]]")[2]
    for name in ("Pitch", "pitch", "PITCH"):
        text = F16_2X2 + DESIGN_LOOPS + "[[design]]" + second.replace('name = "lateral"', f'name = "{name}"')
        with pytest.raises(ConfigError, match=r"design\[2\]\.name: got '" + name + "'"):
            parse_config(text)
    text = F16_2X2 + DESIGN_LOOPS.replace('name = "lateral"', 'name = "pitch-a"').replace('name = "pitch"', 'name = "pitch_a"')
    with pytest.raises(ConfigError, match="only in case or '-'/'_'"):
        parse_config(text)


def test_lookup_prints_the_adaptive_data(sched):
    code, out, err = cli("lookup", sched, "--altitude", "10000", "--airspeed", "500")
    assert code == 0 and err == "", err
    assert "adaptive (observer" in out and "theta_max" in out and "L_nu" in out
    pitch, lateral = out.split("loop 'lateral'")
    assert "adaptive" not in pitch  # the pitch loop has none
    code, out, _ = cli("lookup", sched, "--altitude", "10000", "--airspeed", "500", "--json")
    doc = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    a = {d["loop"]: d for d in doc["loops"]}["lateral"]["adaptive"]
    ref = schedgen.open_schedule(sched).lookup_adaptive("lateral", altitude=10000.0, airspeed=500.0)
    assert a["mode"] == "observer" and a["spec"]["deadzone_e0"] is None
    np.testing.assert_array_equal(a["theta_max"]["values"], ref.theta_max)
    assert a["P"]["rows"] == a["P"]["columns"] == ["e_p_stab", "e_beta", "beta", "p", "r"]
    assert a["e0"]["values"] == float(ref.e0) and np.shape(ref.e0) == ()  # e0 at a scalar query raised TypeError
    assert "adaptive" not in {d["loop"]: d for d in doc["loops"]}["pitch"]


# ================================================================================ found by this sweep


def test_query_values_beyond_the_float_range_or_not_real_are_lookup_errors(sched):
    """A Python int of 400 digits raised OverflowError; lookup_adaptive passed its queries through
    np.asarray(..., float) (TypeError for complex, a silent cast for booleans)."""
    s = schedgen.open_schedule(sched)
    for call in (s.lookup, s.lookup_adaptive):
        loop = "lateral"
        with pytest.raises(schedgen.errors.LookupError_, match="altitude = an integer of 401 digits is not a finite number"):
            call(loop, altitude=10**400, airspeed=500.0)
        with pytest.raises(schedgen.errors.LookupError_, match="airspeed .*complex"):
            call(loop, altitude=0.0, airspeed=500.0 + 1j)
        with pytest.raises(schedgen.errors.LookupError_, match="airspeed = inf is not a finite number"):
            call(loop, altitude=0.0, airspeed=np.array([500.0, np.inf]))
    with pytest.raises(schedgen.errors.LookupError_, match="401 digits"):
        s.lookup_loops(["pitch"], altitude=10**400, airspeed=500.0)
    assert s.lookup("pitch", altitude=2**70, airspeed=500).outside  # a big int that is a float: clamped


@pytest.mark.parametrize("old, new, shown", [
    ("start = 0.1 }", "start = 0.1 }\n[simulate.uncertainty]\nseed = 99999999999999999999",
     "simulate[0].uncertainty.seed: got 99999999999999999999, expected an integer from 0 to 2**63 - 1"),  # internal error writing the file
    ("histories = [0]", "histories = [3]", "simulate[0].histories[0]: point 3 does not exist; the scenario has 1 points"),
    ('where = [{ altitude = 10000.0, airspeed = 500.0 }]', 'where = "cell_centres"', "the scenario has 1 points"),
    ('where = [{ altitude = 10000.0, airspeed = 500.0 }]', 'where = "nodes"', "the scenario has 4 points"),
])
def test_simulate_values_refused_at_parse(tmp_path, old, new, shown):
    """Both failed only after the whole pipeline had run (the seed as an internal error)."""
    scenario = ('\n[[simulate]]\nname = "roll"\nwhere = [{ altitude = 10000.0, airspeed = 500.0 }]\nduration = 0.2\n'
                'rate = 50.0\nhistories = [0]\n[simulate.commands]\np_stab = { type = "step", amplitude = 0.3, start = 0.1 }\n')
    text = F16_2X2 + DESIGN_LOOPS + scenario.replace(old, new, 1)
    if "histories = [3]" not in text and "seed" not in text:
        text = text.replace("histories = [0]", "histories = [4]")
    with pytest.raises(ConfigError) as exc:
        parse_config(text)
    assert shown in str(exc.value)


def test_unreadable_schedule_paths_say_why(tmp_path):
    (tmp_path / "loop.h5").symlink_to("loop.h5")
    (tmp_path / "dangling.h5").symlink_to("gone.h5")
    for name, shown in (("loop.h5", "symbolic link loop"), ("dangling.h5", "symbolic link to 'gone.h5', which does not exist")):
        code, _, err = cli("lookup", tmp_path / name, "--altitude", "0", "--airspeed", "400")  # said "does not exist"
        assert code == USER_ERROR
        one_line(err, shown)


def test_an_axis_too_fine_for_float_resolution_is_one_short_line():
    with pytest.raises(ConfigError) as exc:
        parse_config(F16_2X2.replace("airspeed = [400.0, 600.0]", "airspeed = { start = 400.0, stop = 400.0000000000001, num = 50 }"))
    assert len(str(exc.value)) < 300 and "closer than the numbers' resolution" in str(exc.value)  # listed all 50 values


def test_concurrent_in_place_updates_wait_for_each_other(copy):
    """Two processes updating one file: the read-modify-write windows are serialized by a lock on
    its directory, so neither update is lost; a lock held too long is one line."""
    import subprocess
    import sys
    import time

    from schedgen.errors import OutputError
    from schedgen.safe_io import update_lock

    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDONLY); "
                               "fcntl.flock(fd, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(0.6)",
                               str(copy.parent)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutputError, match="being updated by another schedgen process"):
            with update_lock(copy, "design", timeout=0.1):
                pass
        t0 = time.perf_counter()
        code, _, err = cli("design", copy)  # waits for the holder, then updates
        assert code == 0, err
        assert time.perf_counter() - t0 > 0.3
    finally:
        holder.wait(timeout=10)


def test_results_of_a_replaced_file_are_refused_not_mixed_in(copy, tmp_path, monkeypatch):
    """A 'design' whose schedule was re-trimmed (or a 'margins' whose loop was re-designed) while it
    computed wrote designs of the old envelope, or margins labelled with the new design."""
    from schedgen.run import pipeline

    real_design, real_margins = pipeline.design_envelope, pipeline.margins_envelope
    other = tmp_path / "other.toml"
    other.write_text(F16_2X2.replace("[400.0, 600.0]", "[400.0, 650.0]") + DESIGN_LOOPS)
    redesign = tmp_path / "redesign.toml"  # on the envelope the file has by then (design refuses another)
    redesign.write_text(other.read_text().replace("integral = [10.0]", "integral = [20.0]"))

    def design_then_retrim(env, loops, *a, **k):
        out = real_design(env, loops, *a, **k)
        assert cli("trim", other, "-o", copy, "-q")[0] == 0
        return out

    monkeypatch.setattr(pipeline, "design_envelope", design_then_retrim)
    code, _, err = cli("design", copy)
    assert code == USER_ERROR
    one_line(err, "envelope of the schedule was replaced by another command", "run 'schedgen design' again")
    monkeypatch.setattr(pipeline, "design_envelope", real_design)

    assert cli("design", copy)[0] == 0 and cli("margins", copy)[0] == 0

    redesigned = []

    def margins_then_redesign(designs, spec, *a, **k):
        out = real_margins(designs, spec, *a, **k)
        assert cli("design", copy, "--config", redesign)[0] == 0
        redesigned.append(digest(copy))
        return out

    monkeypatch.setattr(pipeline, "margins_envelope", margins_then_redesign)
    code, _, err = cli("margins", copy)
    assert code == USER_ERROR
    one_line(err, "/design/pitch", "was replaced by another command", "run 'schedgen margins' again")
    assert digest(copy) == redesigned[0]  # the other command's file, untouched by the refused one


def test_a_config_loop_differing_from_the_files_only_in_case_is_refused(copy, tmp_path):
    """'design --config' with loop 'Pitch' added it next to the file's 'pitch' (export-c then refused the file)."""
    pitch = "[[design]]" + DESIGN_LOOPS.split("[[design]]")[1]
    cfg = tmp_path / "P.toml"
    cfg.write_text(F16_2X2 + pitch.replace('name = "pitch"', 'name = "Pitch"'))
    before = digest(copy)
    code, _, err = cli("design", copy, "--config", cfg)
    assert code == USER_ERROR
    one_line(err, "loop 'Pitch' differs from the file's loop 'pitch' only in case")
    assert digest(copy) == before


def _rename_state(f, old, new):
    """Rename a state in every label dataset that lists it (the validator sees a consistent file)."""
    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and obj.dtype.kind == "O" and obj.ndim == 1 \
                and name.rsplit("/", 1)[-1] in ("state", "loop_state", "servo_state", "servo_state_wrt"):
            obj[...] = np.array([new if (x.decode() if isinstance(x, bytes) else x) == old else x for x in obj[()]], dtype=object)
    f.visititems(visit)


def test_names_from_the_file_cannot_end_a_c_comment(copy, tmp_path):
    """A unit or model name holding '*/' ended the header's comment: the rest became C code."""
    with h5py.File(copy, "r+") as f:
        f["altitude"].attrs["units"] = "ft */ int injected; /*"
        f.attrs["model"] = "f16 */ int injected2; /*"
    code, _, err = cli("export-c", copy, "-o", tmp_path / "g.h")
    assert code == 0, err
    text = (tmp_path / "g.h").read_text()
    assert "ft * / int injected; / *" in text and "*/ int injected" not in text
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc:
        import subprocess

        r = subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-fsyntax-only", "-x", "c", str(tmp_path / "g.h")],
                           capture_output=True, text=True)
        assert r.returncode == 0 and "injected" not in r.stderr, r.stderr


def test_labels_that_are_not_the_models_names_are_refused_by_check_simulate_and_export_c(copy, tmp_path):
    """check re-trims the stored model and applied the file's gains by its names: an internal error
    (ValueError: 'qq' is not in list); export-c took the surface limits by these names."""
    with h5py.File(copy, "r+") as f:
        _rename_state(f, "q", "qq")
    schedgen.open_schedule(copy)  # consistent in itself: a lookup is fine
    scenario = tmp_path / "sim.toml"
    scenario.write_text(CONFIG + '[[simulate]]\nname = "s"\nwhere = "nodes"\nduration = 0.1\nrate = 50.0\n'
                        '[simulate.commands]\nnz = { type = "step", amplitude = 0.1, start = 0.05 }\n')
    for args in (("check", copy), ("simulate", copy, "-q", "--config", scenario), ("export-c", copy, "-o", tmp_path / "g.h")):
        code, _, err = cli(*args)
        assert code == USER_ERROR, err
        one_line(err, "/state is [", "'qq'", "but model 'f16' of its stored configuration has")


@pytest.mark.parametrize("old, new, shown", [
    ('"q", "theta"', '"", "theta"', "states name '' is not a name"),
    ('"q", "theta"', '"q\\n", "theta"', "states name 'q\\n' is not a name"),
    ('"q", "theta"', '" q", "theta"', "is not a name"),
    ('outputs=["nz"]', 'outputs=["alpha"]', "'alpha' is both one of the states and one of the outputs"),
])
def test_model_names_must_be_distinct_plain_names(tmp_path, old, new, shown):
    """An empty, multi-line or space-padded state name, or a name both a state and an output, was
    accepted (the output shadowed the state in every config entry that names it)."""
    from test_hostile2 import MODEL, MODEL_CFG

    assert old in MODEL
    (tmp_path / "m.py").write_text(MODEL.replace(old, new, 1))
    (tmp_path / "c.toml").write_text(MODEL_CFG)
    code, _, err = cli("trim", tmp_path / "c.toml", "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, "model 'example_user_model'", shown)


@pytest.mark.parametrize("old, new, shown", [
    ("integral_range = [[1.0, 1e4]]", "integral_range = [[1e300, 1e301]]", "design[0].tune.integral_range[0]: got [1e+300, 1e+301]"),
    ("integral_range = [[1.0, 1e4]]", "integral_range = [[1e-300, 1.0]]", "expected values within [1e-12, 1e+12]"),
    ("tracking_error = 0.2", "tracking_error = 0.2\nstate_scale_range = [1.0, 1e11]", "expected values within [1e-14, 1e+10]"),
    ("tracking_error = 0.2", "tracking_error = 0.2\nhorizon = 1e9", "design[0].tune.horizon: got 1e+09, expected 2 to 100"),
])
def test_tune_ranges_are_bounded_like_the_weights(old, new, shown):
    """[design.weights] refuses weights above 1e12, [design.tune] searched up to 1e301 (numpy cast
    warnings, every point 'not tuned'); a 1e9 rise-time horizon sampled the step 3e6 rise times apart."""
    text = F16_2X2 + "[[design]]" + DESIGN_LOOPS.split("[[design]]")[1] + \
        "[design.tune]\nrise_time_ratio = 1.5\ntracking_error = 0.2\nintegral_range = [[1.0, 1e4]]\n"
    assert old in text
    with pytest.raises(ConfigError) as exc:
        parse_config(text.replace(old, new, 1))
    assert shown in str(exc.value)


def test_axes_beyond_the_table_bound_are_refused_in_config_and_file(copy, tmp_path):
    """Breakpoints -1.7e308, 1.7e308: the interpolation's b - a overflowed (a numpy warning, garbage
    gains from lookup and export-c, 'altitude = inf' from check)."""
    with pytest.raises(ConfigError, match=r"grid.altitude: value 1e\+300 is beyond 1e\+12"):
        parse_config(F16_2X2.replace("[0.0, 20000.0]", "[0.0, 1e300]"))
    with h5py.File(copy, "r+") as f:
        f["altitude"][...] = [-1.7e308, 1.7e308]
    for args in (("lookup", copy, "--altitude", "0", "--airspeed", "500"), ("export-c", copy, "-o", tmp_path / "g.h"), ("check", copy)):
        code, _, err = cli(*args)
        assert code == USER_ERROR, err
        one_line(err, "/altitude", "-1.7e+308", "within +-1e+12")


def test_python_api_misuse_is_a_schedgen_error(sched):
    """lookup_adaptive accepted method='spline' (and any holes/extrapolate), lookup_loops('pitch')
    looked up loops 'p', 'i', ..., parse_config(None) raised AttributeError."""
    s = schedgen.open_schedule(sched)
    for bad in ({"method": "spline"}, {"holes": "zero"}, {"extrapolate": None}):
        with pytest.raises(schedgen.errors.LookupError_, match="unknown; expected one of"):
            s.lookup_adaptive("lateral", altitude=0.0, airspeed=500.0, **bad)
    with pytest.raises(schedgen.errors.LookupError_, match="give one keyword per axis"):
        s.lookup_adaptive("lateral", altitude=0.0, speed=500.0)
    with pytest.raises(schedgen.errors.LookupError_, match="expected a list of loop names"):
        s.lookup_loops("pitch", altitude=0.0, airspeed=500.0)
    for bad in (None, b"[model]"):
        with pytest.raises(ConfigError, match="expected the TOML text as str"):
            parse_config(bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="expected a file path"):
        schedgen.pipeline.load_config(None)  # type: ignore[arg-type]


def test_a_dataset_declaring_more_data_than_the_file_holds_is_refused_unread(copy):
    """An unallocated 10**10-point axis costs nothing on disk; reading it asked for 80 GB."""
    with h5py.File(copy, "r+") as f:
        del f["airspeed"]
        f.create_dataset("airspeed", shape=(10**10,), dtype="f8")
    code, _, err = cli("lookup", copy, "--altitude", "0", "--airspeed", "500")
    assert code == USER_ERROR
    one_line(err, "/airspeed", "declares (10000000000,) values (80 GB)", "more than the")


def test_init_never_overwrites_its_model_file(tmp_path, monkeypatch):
    """'init -m mine.py:build -o mine.py --force' replaced the user's model with the config (data loss)."""
    from test_hostile2 import MODEL

    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.py").write_text(MODEL)
    (tmp_path / "link.toml").symlink_to("mine.py")
    for out in ("mine.py", "link.toml"):
        code, _, err = cli("init", "-m", "mine.py:build", "-o", out, "--force")
        assert code == USER_ERROR
        one_line(err, "is the input file 'mine.py'", "refusing to overwrite an input")
    assert (tmp_path / "mine.py").read_text() == MODEL


def test_no_output_replaces_the_model_file_of_a_schedule_or_config(tmp_path):
    """The rule 'never one of the command's inputs' knew a config's .py model only for run/trim:
    'export-c s.h5 -o m.py', 'report -o m.py' replaced the user's model; a JSBSim aircraft .xml was
    never protected ('export-jsbsim s.h5 -o aircraft.xml', 'run c.toml -o aircraft.xml')."""
    from test_hostile2 import MODEL, MODEL_CFG

    from schedgen.models import model_files

    (tmp_path / "m.py").write_text(MODEL)
    (tmp_path / "c.toml").write_text(MODEL_CFG)
    assert cli("run", tmp_path / "c.toml", "-o", tmp_path / "s.h5", "-q", "-j", "1")[0] == 0
    for args in (("export-c", tmp_path / "s.h5", "-o", tmp_path / "m.py"), ("report", tmp_path / "s.h5", "-o", tmp_path / "m.py")):
        code, _, err = cli(*args)
        assert code == USER_ERROR, err
        one_line(err, "is the input file", "m.py")
    assert (tmp_path / "m.py").read_text() == MODEL
    # without its model export-c wrote a header whose law had no surface limits, silently
    (tmp_path / "m.py").rename(tmp_path / "moved.py")
    code, _, err = cli("export-c", tmp_path / "s.h5", "-o", tmp_path / "g.h")
    assert code == USER_ERROR and not (tmp_path / "g.h").exists()
    one_line(err, "surface limits come from the model of the stored configuration, which cannot be loaded here",
             "m.py", "does not exist")
    (tmp_path / "plane.xml").write_text("<fdm_config/>")
    assert model_files("jsbsim:plane.xml", tmp_path) == [tmp_path / "plane.xml"]
    assert model_files("m.py:build", tmp_path) == [tmp_path / "m.py"] and model_files("f16") == []


def test_flights_of_a_replaced_design_are_refused(copy, tmp_path, monkeypatch):
    """simulate flew the designs it read, then wrote /simulation next to designs replaced meanwhile."""
    from schedgen.run import pipeline

    scenario = tmp_path / "sim.toml"
    scenario.write_text(CONFIG + '[[simulate]]\nname = "s"\nwhere = [{ altitude = 10000.0, airspeed = 500.0 }]\n'
                        'duration = 0.1\nrate = 50.0\n[simulate.commands]\nnz = { type = "step", amplitude = 0.1, start = 0.05 }\n')
    redesign = tmp_path / "redesign.toml"
    redesign.write_text(CONFIG.replace("integral = [10.0]", "integral = [20.0]"))
    real = pipeline.simulate_envelope

    def fly_then_redesign(*a, **k):
        out = real(*a, **k)
        assert cli("design", copy, "--config", redesign)[0] == 0
        return out

    monkeypatch.setattr(pipeline, "simulate_envelope", fly_then_redesign)
    code, _, err = cli("simulate", copy, "-q", "--config", scenario)
    assert code == USER_ERROR
    one_line(err, "designs of", "were replaced by another command while the flights ran")
    with h5py.File(copy) as f:
        assert "simulation" not in f


C_STEP = r"""
#include <stdio.h>
#include "gains.h"
int main(void) {
    schedgen_pitch_state s;
    double x[2] = {0.05, 0.0}, y[1] = {1.0}, r[1] = {0.1}, u[1], bad = 0.0 / 0.0, e0;
    int f1, f2, f3, f4;
    schedgen_pitch_init(&s);
    f1 = schedgen_pitch_step(&s, 10000.0, 500.0, x, y, r, 0.02, u);
    e0 = s.e_yI[0];
    y[0] = bad;
    f2 = schedgen_pitch_step(&s, 10000.0, 500.0, x, y, r, 0.02, u);   /* a NaN measurement */
    y[0] = 1.0;
    f3 = schedgen_pitch_step(&s, 10000.0, 500.0, x, y, r, bad, u);    /* a NaN period */
    f4 = schedgen_pitch_step(&s, 10000.0, 500.0, x, y, r, -0.02, u);  /* a negative period */
    printf("%d %d %d %d %d %d\n", f1, f2, f3, f4, s.e_yI[0] == e0, u[0] == s.u_applied[0] && u[0] == u[0]);
    return 0;
}
"""


def test_c_step_refuses_non_finite_measurements_without_poisoning_its_state(sched, tmp_path):
    """One NaN sample of y_p (or a NaN dt) entered e_yI and stayed there: the law output NaN for good."""
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    assert cli("export-c", sched, "-o", tmp_path / "gains.h", "--loop", "pitch")[0] == 0
    (tmp_path / "main.c").write_text(C_STEP)
    r = subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-Wno-div-by-zero", "-o", str(tmp_path / "m"),
                        str(tmp_path / "main.c"), "-lm"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = subprocess.run([str(tmp_path / "m")], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "-1", "-1", "-1", "1", "1"]


def test_a_config_with_a_bom_reads_and_names_are_at_most_64_characters(tmp_path):
    """A UTF-8 BOM (Windows editors) was 'not valid TOML: Invalid statement (at line 1, column 1)';
    a 100,000-character loop name was accepted (a group name, C identifiers, PNG file names)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(F16_2X2, encoding="utf-8-sig")
    assert schedgen.pipeline.load_config(cfg).shape == (2, 2)
    with pytest.raises(ConfigError, match=r"design\[0\].name: got 'p{65}', expected a name of at most 64"):
        parse_config(F16_2X2 + DESIGN_LOOPS.replace('name = "pitch"', 'name = "' + "p" * 65 + '"'))
    with pytest.raises(ConfigError, match=r"got 'p{76}\.\.\., expected"):  # the error line shows it cut
        parse_config(F16_2X2 + DESIGN_LOOPS.replace('name = "pitch"', 'name = "' + "p" * 100_000 + '"'))
    parse_config(F16_2X2 + DESIGN_LOOPS.replace('name = "pitch"', 'name = "' + "p" * 64 + '"'))


def test_an_edited_jsbsim_aircraft_never_resumes_old_chunks(tmp_path):
    """The work tag digested the jsbsim package's __init__.py for 'jsbsim:plane.xml', not the
    aircraft: an aircraft edited between Ctrl-C and --resume reused chunks of the old one."""
    pytest.importorskip("jsbsim")
    from schedgen.models import model_files
    from schedgen.run.store import model_source_digest

    source = model_files("jsbsim:c172x")[0]
    plane = tmp_path / "plane.xml"
    plane.write_text(source.read_text())
    files = model_files("jsbsim:plane.xml", tmp_path)
    assert files[0] == plane and any(f.name.startswith("eng_") for f in files)  # its engine file too
    before = model_source_digest("jsbsim:plane.xml", tmp_path)
    plane.write_text(source.read_text().replace("</fdm_config>", "<!-- edited --></fdm_config>"))
    assert model_source_digest("jsbsim:plane.xml", tmp_path) not in ("", before)


def test_a_dollar_in_a_unit_or_name_does_not_break_plot_or_report(copy, tmp_path):
    """matplotlib parsed '$x^$' (a unit from a user model or a tampered file) as mathtext and raised:
    'internal error: ValueError: ParseSyntaxException' from plot and report."""
    pytest.importorskip("matplotlib")
    with h5py.File(copy, "r+") as f:
        f["altitude"].attrs["units"] = "$x^$"
        _rename_state(f, "q", "q$^")
        del f["margins"]  # mathtext is off for the whole command (plain_text): the cheaper figures show it
    code, _, err = cli("plot", copy, "-o", tmp_path / "png", "--loop", "pitch")  # report draws the same figures
    assert code == 0, err

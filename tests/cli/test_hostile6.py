"""Sixth hostile-input sweep: the leftovers of the fifth. A check that checked nothing, flights that
fail after the whole design, flight work without a bound, and simulate numbers that were still
accepted (a max_step beyond the period, requirement ratios of 1e+-300). Every case asserts the exit
code and a one-line stderr naming the field, the value and what was expected; file cases also what
was or was not written.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from conftest import DESIGN_LOOPS, DESIGN_SECTIONS, F16_2X2, cli, one_line, refused

from schedgen.analysis.simulate.spec import (
    MAX_FLIGHT_STEPS,
    RISE_TIME_RATIO_RANGE,
    TRACKING_ERROR_RANGE,
)
from schedgen.cli.exit_codes import REQUIREMENTS_NOT_MET, USER_ERROR
from schedgen.config import parse_config

SCENARIO = """
[[simulate]]
name = "s"
where = [{ altitude = 10000.0, airspeed = 500.0 }]
duration = 0.1
rate = 50.0
[simulate.commands]
p_stab = { type = "step", amplitude = 0.3, start = 0.02 }
"""
CONFIG = F16_2X2 + DESIGN_LOOPS


# ================================================================================ 1. a vacuous check


# 2 x 2 F-16 whose one cell has infeasible corners (slow and high: the holes of conftest.SMALL)
HOLED = """
[model]
name = "f16"
parameters = { xcg = 0.35 }
[grid]
altitude = [20000.0, 40000.0]
airspeed = [150.0, 350.0]
[condition]
flight_path_angle = 0.0
""" + DESIGN_SECTIONS


@pytest.fixture(scope="module")
def holed(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile6")
    (d / "c.toml").write_text(HOLED)
    code, _, err = cli("run", d / "c.toml", "-o", d / "s.h5", "-q", "-j", "1")
    assert code == 0, err
    return d / "s.h5"


def test_a_check_that_checked_no_cell_does_not_pass(holed):
    """Every cell skipped (a corner without a design) exited 0 with 'all checked cells pass'. It
    is exit 3, as for failing cells (the requirement is not shown to be met), with the reason on
    stderr, also with -q."""
    from schedgen.analysis.check import check_schedule

    with h5py.File(holed) as f:
        assert not f["design/pitch/designed"][()].all()  # the premise: the one cell has a hole corner
    result = check_schedule(holed)
    assert result.ok and not result.passed  # nothing fails, nothing was checked
    assert [lc.loop for lc in result.unchecked] == ["pitch", "lateral"]
    code, out, err = cli("check", holed)
    assert code == REQUIREMENTS_NOT_MET
    assert "all checked cells pass" not in out and "no cell checked for ['pitch', 'lateral']" in out
    line = one_line(err, "check: no cell could be checked for 2 loop(s)",
                    "loop 'pitch': 1 cell(s): 1 with a corner that has no design", "expected at least one cell", "exit code 3")
    code, out, err = cli("check", holed, "-q")
    assert (code, out) == (REQUIREMENTS_NOT_MET, "") and one_line(err) == line
    code, _, err = cli("check", holed, "--loop", "lateral", "-q")
    assert code == REQUIREMENTS_NOT_MET
    one_line(err, "for 1 loop(s) (loop 'lateral':")


def test_a_cell_whose_centre_does_not_trim_is_not_a_check():
    """Cells checked but none trimmable at the centre: also nothing shown (the count says why)."""
    from schedgen.analysis.check import CellCheck, CheckResult, LoopCheck

    cell = CellCheck((0, 0), {}, {}, {}, "untrimmable", trim_reason="no trim")
    loops = [LoopCheck("pitch", [cell], 2, ("elevator",)), LoopCheck("lateral", [], 0, ("aileron",))]
    r = CheckResult(None, ("altitude", "airspeed"), {}, (6.0, 45.0), loops)
    assert r.ok and not r.passed
    msg = r.unchecked_message()
    assert "loop 'pitch': 3 cell(s): 2 with a corner that has no design, 1 whose centre cannot be trimmed" in msg
    assert "loop 'lateral': the grid has no cell" in msg
    ok = CellCheck((0, 0), {}, {}, {}, "ok")
    assert CheckResult(None, (), {}, (6.0, 45.0), [LoopCheck("pitch", [ok, cell], 0, ())]).passed


# ================================================================================ 2. flights that fail after the design


def test_flights_that_fail_after_the_design_keep_the_schedule(tmp_path):
    """A [[simulate]] whose pitch loop has no designed point failed after trim, design and margins
    and wrote nothing. The schedule is now written (atomically, as without the flights: equal to a
    --no-simulate run) and the flights' problem is the one error line (exit 1)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.replace('inputs = ["elevator"]', 'inputs = ["throttle"]') + SCENARIO)  # nz by throttle: rank fails
    out = tmp_path / "o.h5"
    code, _, err = cli("run", cfg, "-o", out, "-q", "-j", "1")
    assert code == USER_ERROR
    one_line(err, "simulate: loop 'pitch' has no designed point to fly", "rank condition",
             f"the schedule (without /simulation) was written to '{out}'", f"'schedgen simulate {out}'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "o.h5"]  # no temporary, no chunk store
    code, _, err = cli("run", cfg, "-o", tmp_path / "ref.h5", "-q", "-j", "1", "--no-simulate")
    assert code == 0, err
    with h5py.File(out) as f, h5py.File(tmp_path / "ref.h5") as g:
        assert "simulation" not in f and set(f) == set(g)
        for name in ("trim/x", "design/lateral/K_I", "design/pitch/designed", "margins/lateral/input_pm_deg"):
            assert np.array_equal(f[name][()], g[name][()], equal_nan=True), name
    code, _, err = cli("lookup", out, "--loop", "lateral", "--altitude", "0", "--airspeed", "400")
    assert code == 0, err  # a valid schedule


# ================================================================================ 3. a bound on the flight work


def test_flight_work_beyond_the_bound_is_refused_before_any_work(tmp_path):
    """where = "nodes" on a 200 x 200 grid, 200 s at 100 Hz: 1.6e9 RK4 point-steps (over 2 h of
    CPU) was accepted and would have started after the whole design. Refused when parsed, naming
    the scenario, its factors and the bound; the sum over scenarios counts."""
    grid = F16_2X2.replace("altitude = [0.0, 20000.0]", "altitude = { start = 0.0, stop = 40000.0, num = 200 }") \
        .replace("airspeed = [400.0, 600.0]", "airspeed = { start = 300.0, stop = 900.0, num = 200 }")
    nodes = SCENARIO.replace('where = [{ altitude = 10000.0, airspeed = 500.0 }]', 'where = "nodes"') \
        .replace("rate = 50.0", "rate = 100.0")  # the default max_step 0.005 s: 2 RK4 steps per period
    big = nodes.replace("duration = 0.1", "duration = 200.0")
    refused(grid + DESIGN_LOOPS + big,
             "simulate[0]: 's' flies 40,000 points (nodes) x 20,000 samples x 2 RK4 steps per period = 1.6e+09 "
             "point-steps (1.6e+09 for all 1 scenario(s), about 2.3 h of CPU)",
             f"expected at most {MAX_FLIGHT_STEPS:,.0f}", "fly listed points or cell_centres of a coarser grid")
    # 8e8 and 7.9e8 (199 x 199 cell centres): under the bound each, above it together
    half = nodes.replace("duration = 0.1", "duration = 100.0")
    centres = half.replace('name = "s"', 'name = "t"').replace('where = "nodes"', 'where = "cell_centres"')
    refused(grid + DESIGN_LOOPS + half + centres, "simulate[0]: 's' flies 40,000 points", "1.59e+09 for all 2 scenario(s)")
    parse_config(grid + DESIGN_LOOPS + half)
    parse_config(grid + DESIGN_LOOPS + centres)
    cfg = tmp_path / "c.toml"
    cfg.write_text(grid + DESIGN_LOOPS + big)
    code, _, err = cli("run", cfg, "-o", tmp_path / "o.h5", "-q")
    assert code == USER_ERROR
    one_line(err, "simulate[0]: 's' flies 40,000 points")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


# ================================================================================ 4. simulate numbers still accepted


def test_a_max_step_beyond_the_period_isrefused():
    """max_step = 10 s at 50 Hz was taken as one step per period without a word."""
    refused(CONFIG + SCENARIO.replace("rate = 50.0", "rate = 50.0\nmax_step = 10.0"),
             "simulate[0].max_step: got 10 s, expected at most the controller period 0.02 s (rate 50 Hz)")
    refused(CONFIG + SCENARIO.replace("rate = 50.0", "rate = 50.0\nmax_step = 0.0201"), "got 0.0201 s")
    sc = parse_config(CONFIG + SCENARIO.replace("rate = 50.0", "rate = 50.0\nmax_step = 0.02")).simulate[0]
    assert sc.max_step == 0.02  # the period itself: one step
    # the default (0.005 s) is not refused at rates above 200 Hz: it is then one step per period
    assert parse_config(CONFIG + SCENARIO.replace("rate = 50.0", "rate = 1000.0")).simulate[0].max_step == 0.005


@pytest.mark.parametrize("field, bounds", [("rise_time_ratio", RISE_TIME_RATIO_RANGE), ("tracking_error", TRACKING_ERROR_RANGE)])
@pytest.mark.parametrize("value", ["1e300", "1e-300"])
def test_absurd_requirement_ratios_arerefused(field, bounds, value):
    """A ratio of 1e300 passed every point, 1e-300 failed every one: neither is a requirement."""
    text = CONFIG + SCENARIO + f"[simulate.requirements]\n{field} = {value}\n"
    lo, hi = bounds
    refused(text, f"simulate[0].requirements.{field}: got {float(value):g}, expected a value between {lo:g} and {hi:g}")
    for ok in (lo, hi):
        sc = parse_config(text.replace(value, repr(ok))).simulate[0]
        assert getattr(sc.requirements, field) == ok

"""Bad adaptive configuration and bad scenario uncertainty: one line naming the field, exit 1, no file."""

import pytest
from conftest import LATERAL_LOOP, SMALL_F16
from typer.testing import CliRunner

from schedgen.cli import app

runner = CliRunner()

GOOD = 'mode = "mrac"\nnu = 0.1\ngamma = 1000.0\nlambda_min = 0.25\nregressor = ["state", "bias"]\n'
SCEN = """
[[simulate]]
name = "deg"
where = [{{ altitude = 20000.0, airspeed = 400.0 }}]
duration = 1.0
rate = 50.0
{extra}
[simulate.commands]
p_stab = {{ type = "step", amplitude = 0.1, start = 0.1 }}
"""


def adaptive(text):
    return SMALL_F16 + LATERAL_LOOP + "[design.adaptive]\n" + text


BAD = [
    ("nu zero", adaptive(GOOD.replace("nu = 0.1", "nu = 0.0")), "design[0].adaptive.nu: got 0.0"),
    ("nu negative", adaptive(GOOD.replace("nu = 0.1", "nu = -1.0")), "design[0].adaptive.nu: got -1.0"),
    ("gamma zero", adaptive(GOOD.replace("gamma = 1000.0", "gamma = 0.0")), "design[0].adaptive.gamma: got 0.0"),
    ("gamma block negative", adaptive(GOOD.replace("gamma = 1000.0", "gamma = { state = 10.0, bias = -1.0 }")),
     "design[0].adaptive.gamma.bias: got -1.0"),
    ("lambda_min above 1", adaptive(GOOD.replace("lambda_min = 0.25", "lambda_min = 1.5")),
     "design[0].adaptive.lambda_min: got 1.5, expected a number in (0, 1]"),
    ("lambda_min zero", adaptive(GOOD.replace("lambda_min = 0.25", "lambda_min = 0.0")), "design[0].adaptive.lambda_min: got 0.0"),
    ("unknown regressor term", adaptive(GOOD.replace('["state", "bias"]', '["state", "sin(beta)"]')),
     "design[0].adaptive.regressor[1]"),
    ("abs term of a non-state", adaptive(GOOD.replace('["state", "bias"]', '["state", "abs(alpha)*p"]')),
     "design[0].adaptive.regressor[1]"),
    ("unknown mode", adaptive(GOOD.replace('"mrac"', '"l1"')), "design[0].adaptive.mode"),
    ("unknown key", adaptive(GOOD + "rate = 3.0\n"), "design[0].adaptive.rate: unknown key"),
    ("lambda out of range", SMALL_F16 + LATERAL_LOOP + SCEN.format(extra="uncertainty = { effectiveness = { aileron = 0.0 } }\n"),
     "simulate[0].uncertainty.effectiveness.aileron: got 0.0"),
    ("effectiveness of an undriven input", SMALL_F16 + LATERAL_LOOP + SCEN.format(extra="uncertainty = { effectiveness = { throttle = 0.5 } }\n"),
     "simulate[0].uncertainty.effectiveness.throttle"),
    ("matched term unknown", SMALL_F16 + LATERAL_LOOP + SCEN.format(extra='uncertainty = { matched = { aileron = { "beta^2" = 1.0 } } }\n'),
     "simulate[0].uncertainty.matched.aileron: term 'beta^2'"),
    ("noise negative", SMALL_F16 + LATERAL_LOOP + SCEN.format(extra="uncertainty = { noise = { p = -0.1 } }\n"), "simulate[0].uncertainty.noise.p"),
    ("unknown controller", SMALL_F16 + LATERAL_LOOP + SCEN.format(extra='controllers = ["baseline", "l1"]\n'), "simulate[0].controllers[1]"),
]


@pytest.mark.parametrize("label, text, message", BAD, ids=[b[0] for b in BAD])
def test_bad_adaptive_config_one_line(write_config, tmp_path, label, text, message):
    cfg = write_config(text)
    out_file = tmp_path / "out.h5"
    result = runner.invoke(app, ["run", str(cfg), "-o", str(out_file), "--quiet", "-j", "1"])
    out = result.output
    assert result.exit_code == 1, out
    assert message in out, out
    assert "Traceback" not in out and out.strip().count("\n") == 0, out
    assert not out_file.exists()


def test_adaptive_controller_without_adaptive_loop_one_line(write_config, tmp_path):
    cfg = write_config(SMALL_F16 + LATERAL_LOOP + SCEN.format(extra='controllers = ["baseline", "adaptive"]\n'))
    out_file = tmp_path / "out.h5"
    result = runner.invoke(app, ["run", str(cfg), "-o", str(out_file), "--quiet", "-j", "1"])
    assert result.exit_code == 1, result.output
    assert "no [[design]] loop has a [design.adaptive] table" in result.output  # at parse, before any work
    assert result.output.strip().count("\n") == 0 and not out_file.exists()

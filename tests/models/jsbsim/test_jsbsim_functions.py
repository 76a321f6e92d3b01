"""The JSBSim function language and tables of the import against JSBSim's own evaluation.

A copy of JSBSim's f16 gets extra ``<aerodynamics>`` functions, one per operation of the function
language (and 1-, 2- and 3-D tables evaluated inside and outside their breakpoints, where JSBSim
holds the end values); JSBSim evaluates them at random states and the import must give the same
values (relative 1e-8, absolute 1e-9: both evaluate the same operations; the oracle's altitude
is resolved to 4e-5 ft, which moves the Mach number by about 2e-10). Also: every unsupported construct is one clear error line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from schedgen.errors import ModelError
from schedgen.models.jsbsim.model import build, build_with_diagnostics

A = "<p>aero/alpha-rad</p>"
B = "<p>aero/beta-rad</p>"
M = "<p>velocities/mach</p>"
E = "<p>fcs/elevator-pos-rad</p>"

FUNCTIONS = {
    "sum": f"<sum>{A}{B}<v>0.5</v></sum>",
    "difference": f"<difference>{A}{B}{M}</difference>",
    "product": f"<product>{A}{M}<v>3</v>{E}</product>",
    "quotient": f"<quotient>{A}{M}</quotient>",
    "pow": f"<pow>{M}<v>1.7</v></pow>",
    "abs": f"<abs>{B}</abs>",
    "sin": f"<sin>{A}</sin>",
    "cos": f"<cos>{B}</cos>",
    "tan": f"<tan>{A}</tan>",
    "asin": f"<asin>{B}</asin>",
    "acos": f"<acos>{B}</acos>",
    "atan": f"<atan>{M}</atan>",
    "atan2": f"<atan2>{B}{A}</atan2>",
    "exp": f"<exp>{A}</exp>",
    "ln": f"<ln>{M}</ln>",
    "log10": f"<log10>{M}</log10>",
    "sqrt": f"<sqrt>{M}</sqrt>",
    "min": f"<min>{A}{B}<v>0.1</v></min>",
    "max": f"<max>{A}{B}<v>0.1</v></max>",
    "avg": f"<avg>{A}{B}{M}</avg>",
    "todegrees": f"<todegrees>{A}</todegrees>",
    "toradians": "<toradians><p>aero/alpha-deg</p></toradians>",
    "ifthen": f"<ifthen><lt>{A}{B}</lt>{M}<v>-2</v></ifthen>",
    "logic": f"<sum><and><gt>{A}<v>0</v></gt><ge>{M}<v>0.5</v></ge></and><or><le>{B}<v>0</v></le><eq>{B}<v>0.1</v></eq></or><not><nq>{A}{A}</nq></not></sum>",
    "sign": f"<sign>{B}</sign>",
    "integer": f"<integer><product>{B}<v>10</v></product></integer>",
    "fraction": f"<fraction><product>{B}<v>10</v></product></fraction>",
    "negated": "<product><p>-aero/beta-rad</p><pi/></product>",
    "nested": f"<quotient><sum><p>aero/function/test/sin</p><v>2</v></sum><difference><v>3</v><cos>{A}</cos></difference></quotient>",
    "table1": """<table><independentVar>aero/alpha-rad</independentVar><tableData>
        -0.1 -0.3
         0.0  0.1
         0.2  0.9
         0.3  0.7 </tableData></table>""",
    "table2": """<table><independentVar lookup="row">aero/alpha-rad</independentVar>
        <independentVar lookup="column">velocities/mach</independentVar><tableData>
                0.4   0.8   1.2
        -0.1   1.0   2.0   4.0
         0.1   1.5   2.5   3.0
         0.4   0.5   3.5   2.0 </tableData></table>""",
    "table3": """<table><independentVar lookup="row">aero/alpha-rad</independentVar>
        <independentVar lookup="column">aero/beta-rad</independentVar>
        <independentVar lookup="table">velocities/mach</independentVar>
        <tableData breakPoint="0.5">
               -0.2   0.2
         0.0   1.0    2.0
         0.3   3.0    5.0 </tableData>
        <tableData breakPoint="1.0">
               -0.3   0.0   0.3
        -0.1   0.0   1.0   2.0
         0.2   4.0   2.0   1.0
         0.5   1.0   1.0   7.0 </tableData></table>""",
}


def _synthetic(tmp_path: Path) -> Path:
    jsbsim = pytest.importorskip("jsbsim")
    src = Path(jsbsim.get_default_root_dir()) / "aircraft" / "f16" / "f16.xml"
    text = src.read_text()
    funcs = "".join(f'<function name="aero/function/test/{k}">{v}</function>\n' for k, v in FUNCTIONS.items())
    text = text.replace("<aerodynamics>", "<aerodynamics>\n" + funcs, 1)
    out = tmp_path / "f16fn.xml"
    out.write_text(text)
    return out


def test_function_language_matches_jsbsim(tmp_path):
    pytest.importorskip("jsbsim")
    from jsbsim_oracle import Oracle

    path = _synthetic(tmp_path)
    names = tuple(f"aero/function/test/{k}" for k in FUNCTIONS)
    model, diag, _ = build_with_diagnostics(str(path), properties=names)
    oracle = Oracle(str(path), tmp_path / "oracle", dict(model.parameters))
    rng = np.random.default_rng(7)
    for _ in range(60):
        x = np.zeros(model.nx)
        x[0] = rng.uniform(200.0, 1400.0)  # Mach 0.2..1.3: beyond the tables' ends too
        x[1] = rng.uniform(-0.3, 0.7)
        x[2] = rng.uniform(-0.4, 0.4)
        x[11] = rng.uniform(0.0, 30000.0)
        u = np.array([0.5, rng.uniform(-20, 20), 0.0, 0.0])
        oracle.evaluate(x, u)
        theirs = np.array([oracle.fdm[n] for n in names])
        ours = np.asarray(diag(x, u, 0.0, 0.0, 0.0)[7]).ravel()
        for n, a, b in zip(names, ours, theirs, strict=True):
            assert a == pytest.approx(b, rel=1e-8, abs=1e-9), f"{n}: ours {a}, JSBSim {b} at alpha {x[1]}, beta {x[2]}"


def _aircraft_with(tmp_path: Path, old: str, new: str, name: str = "broken.xml") -> Path:
    jsbsim = pytest.importorskip("jsbsim")
    src = Path(jsbsim.get_default_root_dir()) / "aircraft" / "c172x" / "c172x.xml"
    text = src.read_text()
    assert old in text
    out = tmp_path / name
    out.write_text(text.replace(old, new, 1))
    return out


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ("<value>0.032</value>", "<random/>", r"broken\.xml:\d+ <random>: operation <random> is not supported"),
        ("<property>aero/qbar-area</property>\n                    <value>0.032</value>",
         "<property>aero/qbar-area</property><property>accelerations/udot-ft_sec2</property>",
         r"broken\.xml:\d+ <property>: property 'accelerations/udot-ft_sec2' is not supported .*previous time step"),
        ("<value>0.032</value>", "<quotient><v>1</v></quotient>", r"<quotient> takes 2 arguments, found 1"),
        ("<axis name=\"DRAG\">", "<axis name=\"DRAGG\">", r"broken\.xml:\d+ <axis>: unknown axis 'DRAGG'"),
        ("<engine file=\"eng_io320\">", "<engine file=\"no_such_engine\">", r"<engine>: engine file 'no_such_engine\.xml' not found"),
        ("<thruster file=\"prop_75in2f\">", "<thruster file=\"direct\">", r"a <piston_engine> with a <direct> thruster is not supported"),
        ("<ground_reactions>", "<buoyant_forces></buoyant_forces>\n<ground_reactions>", r"broken\.xml:\d+ <buoyant_forces>: unsupported element"),
        ("<tableData>\n                            -0.349  0.108", "<tableData>\n                            0.349  0.108", r"breakpoints must be strictly increasing"),
        ("Drag at zero lift.", "Drag at zero lift. <![CDATA[ & ]]>", None),
    ],
)  # fmt: skip
def test_unsupported_xml_is_one_clear_line(tmp_path, old, new, expect):
    path = _aircraft_with(tmp_path, old, new)
    if expect is None:
        build(str(path))  # harmless text is accepted
        return
    with pytest.raises(ModelError, match=expect) as err:
        build(str(path))
    assert "\n" not in str(err.value)


def test_bad_names_parameters_and_files(tmp_path):
    pytest.importorskip("jsbsim")
    with pytest.raises(ModelError, match="jsbsim has no aircraft 'nope'"):
        build("nope")
    with pytest.raises(ModelError, match="does not exist"):
        build("missing/aircraft.xml", base_dir=tmp_path)
    with pytest.raises(ModelError, match=r"\['xcg'\] are not used"):
        build("c172x", xcg=0.3)
    with pytest.raises(ModelError, match="not a finite number"):
        build("c172x", mixture=float("nan"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<fdm_config><metrics></fdm_config>")
    with pytest.raises(ModelError, match=r"bad\.xml:1: not well-formed XML"):
        build(str(bad))
    other = tmp_path / "other.xml"
    other.write_text("<plane/>")
    with pytest.raises(ModelError, match="not a JSBSim aircraft file"):
        build(str(other))


def test_input_without_effect_is_an_error(tmp_path):
    path = _aircraft_with(tmp_path, "<property>fcs/rudder-pos-rad</property>\n                    <value>0.098</value>", "<value>0.0</value>")
    text = path.read_text().replace("fcs/rudder-pos-rad", "fcs/no-rudder")
    path.write_text(text)
    with pytest.raises(ModelError, match="input 'rudder' has no effect"):
        build(str(path), **{"fcs/no-rudder": 0.0})


def test_parameters_change_the_model():
    pytest.importorskip("jsbsim")
    base = build("c172x")
    flaps = build("c172x", **{"fcs/flap-pos-deg": 20.0})
    light = build("c172x", **{"propulsion/tank[0]/contents-lbs": 0.0})
    x = np.zeros(base.nx)
    x[0], x[1], x[11], x[12] = 150.0, 0.05, 3000.0, 2300.0
    u = np.array([0.7, 0.0, 0.0, 0.0])
    assert flaps.parameters["fcs/flap-pos-deg"] == 20.0
    # flaps add lift: the angle-of-attack rate (down-going lift) grows
    assert flaps.evaluate(x, u)[1] < base.evaluate(x, u)[1]
    assert light.evaluate(x, u)[0] != base.evaluate(x, u)[0]
    assert math.isfinite(base.evaluate(x, u).sum())


def test_dotted_parameter_names_and_cycles(tmp_path):
    pytest.importorskip("jsbsim")
    a = build("c172x", **{"fcs.flap-pos-deg": 10.0})
    b = build("c172x", **{"fcs/flap-pos-deg": 10.0})
    assert a.parameters == b.parameters
    # a function defined in terms of itself is an error naming the loop
    path = _aircraft_with(
        tmp_path, '<function name="aero/coefficient/CDo">', '<function name="aero/coefficient/CDo"><description>x</description>'
    )
    text = path.read_text().replace("<value>0.032</value>", "<property>aero/coefficient/CDo</property>", 1)
    path.write_text(text)
    with pytest.raises(ModelError, match="defined in terms of itself"):
        build(str(path))

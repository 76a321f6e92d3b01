"""One-off conversion of the reference F-16 data (TOML) into schedgen's packaged JSON.

Run once by a developer who has the reference file; schedgen itself only reads the JSON::

    python bench/convert_f16_data.py /work/shared/reference/f16_stevens_lewis.toml \
        schedgen/models/data/f16_stevens_lewis.json

Layout of the output: every table is ``{"axes": [...], "breakpoints": {axis: [...]},
"values": ...}``; for a 2-D table ``values[i][j]`` belongs to ``breakpoints[axes[0]][i]`` and
``breakpoints[axes[1]][j]`` (the reference's row/column orientation is kept, and spelled out).
"""

from __future__ import annotations

import json
import re
import sys
import tomllib
from pathlib import Path


def table2(t: dict, row: str | None = None, col: str | None = None) -> dict:
    """A 2-D reference table in the packaged layout (rows first)."""
    row = row or t["row_variable"]
    col = col or t["col_variable"]
    values = t["values"]
    rb, cb = t["row_breakpoints"], t["col_breakpoints"]
    assert len(values) == len(rb) and all(len(r) == len(cb) for r in values), (row, col)
    return {"axes": [row, col], "breakpoints": {row: rb, col: cb}, "values": values}


def convert(src: dict) -> dict:
    """Restructure the reference data; numbers are copied unchanged."""
    aero, eng, mass, geo = src["aero"], src["engine"], src["mass"], src["geometry"]
    alpha = aero["alpha_deg"]
    for name in ("CX", "CM", "CL", "CN", "DLDA", "DLDR", "DNDA", "DNDR", "DAMP"):
        assert aero[name]["col_breakpoints"] == alpha, name
    assert aero["CZ"]["breakpoints"] == alpha
    damp = aero["DAMP"]
    assert damp["names"] == ["CXq", "CYr", "CYp", "CZq", "Clr", "Clp", "Cmq", "Cnr", "Cnp"]
    thrust = eng["thrust"]
    out = {
        "schema": "schedgen-f16-data/1",
        "source": {
            "citation": (
                "Stevens, B. L., Lewis, F. L., and Johnson, E. N., Aircraft Control and Simulation, "
                "3rd ed., Wiley, 2015, Appendix A (F-16 model); wind-tunnel data from Nguyen, L. T. et al., "
                "Simulator Study of Stall/Post-Stall Characteristics of a Fighter Airplane with Relaxed "
                "Longitudinal Static Stability, NASA TP-1538, 1979"
            ),
            "variant": src["source"]["variant"],
            "how_obtained": src["source"]["how_obtained"],
            "cross_checked": [f"{c['repo']}@{c['commit'][:12]}" for c in src["source"]["cross_checked"]],
            "typos_avoided": src["notes"]["disagreements"],
            "unresolved": src["notes"]["unresolved"],
            "converted_by": "bench/convert_f16_data.py from f16_stevens_lewis.toml (schema_version 1)",
        },
        "conventions": {
            "table_angles": "deg (alpha, beta, elevator, aileron, rudder); states are rad and rad/s",
            "layout": "values[i][j] belongs to breakpoints[axes[0]][i] and breakpoints[axes[1]][j]",
            "interpolation": src["conventions"]["interpolation"],
            "units": "ft, s, slug, lbf, deg Rankine",
            "rad_to_deg": aero["rad_to_deg"],
        },
        "mass": {
            "mass_slug": mass["mass_slug"],
            "inverse_mass_per_slug": mass["inverse_mass_per_slug"],
            "weight_lbf": mass["weight_lbf"],
            "g_ft_s2": mass["g_ft_s2"],
            "inertia_slug_ft2": {k: mass[f"{k}_slug_ft2"] for k in ("Jxx", "Jyy", "Jzz", "Jxz")},
            "Jxz_convention": mass["Jxz_convention"],
            "hx_slug_ft2_s": mass["hx_slug_ft2_s"],
            "c1_to_c9": mass["c1_to_c9"],
            "c1_to_c9_note": "rounded inertia combinations; the published Table 3.5-2 check needs these",
        },
        "geometry": {"S_ft2": geo["S_ft2"], "b_ft": geo["b_ft"], "cbar_ft": geo["cbar_ft"], "xcgr": geo["xcgr"], "xcg_nominal": geo["xcg_nominal"]},
        "controls": src["controls"],
        "atmosphere": src["atmosphere"],
        "engine": {
            "tgear": eng["tgear"],
            "pdot": eng["pdot"],
            "rtau": eng["rtau"],
            "thrust": {
                "mil_switch_pct": thrust["mil_switch_pct"],
                **{
                    key: table2({**thrust, "values": thrust[key]["values"]})
                    for key in ("IDLE", "MIL", "MAX")
                },
            },
        },
        "aero": {
            "alpha_deg": alpha,
            "ail_normalization_deg": aero["ail_normalization_deg"],
            "rdr_normalization_deg": aero["rdr_normalization_deg"],
            "CX": table2(aero["CX"]),
            "CM": table2(aero["CM"]),
            "CZ": {
                "axes": ["alpha_deg"],
                "breakpoints": {"alpha_deg": alpha},
                "values": aero["CZ"]["values"],
                "beta_scale_deg": aero["CZ"]["beta_scale_deg"],
                "el_coefficient": aero["CZ"]["el_coefficient"],
                "el_normalization_deg": aero["CZ"]["el_normalization_deg"],
            },
            "CY": {k: v for k, v in aero["CY"].items() if k != "description"},
            "CL": {**table2(aero["CL"]), "symmetry": "odd in beta: sign(beta) * table(alpha, |beta|)"},
            "CN": {**table2(aero["CN"]), "symmetry": "odd in beta: sign(beta) * table(alpha, |beta|)"},
            "DLDA": table2(aero["DLDA"]),
            "DLDR": table2(aero["DLDR"]),
            "DNDA": table2(aero["DNDA"]),
            "DNDR": table2(aero["DNDR"]),
            "DAMP": {
                "axes": ["alpha_deg"],
                "breakpoints": {"alpha_deg": alpha},
                "coefficients": {n: row for n, row in zip(damp["names"], damp["values"], strict=True)},
            },
        },
        "check_case_3_5_2": {k: v for k, v in src["check_case_3_5_2"].items()},
    }
    for t in ("IDLE", "MIL", "MAX"):
        out["engine"]["thrust"][t]["units"] = "lbf"
    return out


if __name__ == "__main__":
    src_path, dst_path = Path(sys.argv[1]), Path(sys.argv[2])
    data = convert(tomllib.loads(src_path.read_text()))
    text = json.dumps(data, indent=1)
    # one table row (a list of numbers) per line, so the file reads like the printed tables
    text = re.sub(r"\[\s*(-?[0-9][^\[\]{}\"]*?)\s*\]", lambda m: "[" + re.sub(r"\s+", " ", m.group(1)) + "]", text)
    assert json.loads(text) == data
    dst_path.write_text(text + "\n")
    print(f"wrote {dst_path}")

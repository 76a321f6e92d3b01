"""One self-contained HTML report of a schedule: what a reviewer reads instead of the HDF5 file.

:func:`write_report` renders the plots of :mod:`schedgen.export.plot` (and, with ``at``, those of
:mod:`schedgen.export.point`) and inlines them as base64 PNG, so the page is one file with no
external resource: the envelope map and trim infeasibility reasons, per loop the gain and margin
plots, the requirement failures as a table, and the provenance (model, configuration text,
schedgen version, file and configuration SHA-256 digests, stage by stage). A small inline script
reports an image the browser could not decode on the console and counts the decoded images in
``data-images-ok`` on ``<body>`` (what the browser test reads).
"""

from __future__ import annotations

import base64
import hashlib
import html
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from schedgen.errors import SchedgenError, ScheduleFileError
from schedgen.safe_io import atomic_text, check_output, file_name
from schedgen.schedule.file import (
    check_schedule_file,
    decode_strings,
    locked_message,
    schedule_inputs,
)

__all__ = ["write_report"]

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1400px; color: #222; background: #fff; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .6em 0; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
img { max-width: 100%; border: 1px solid #eee; margin: .5em 0; }
pre { background: #f7f7f7; padding: 1em; overflow-x: auto; font-size: .85em; }
.fail { color: #b00020; } .ok { color: #1b7e2a; } .note { color: #666; font-size: .9em; }
"""

_SCRIPT = """
window.addEventListener('load', function () {
  var ok = 0;
  for (var i = 0; i < document.images.length; i++) {
    var img = document.images[i];
    if (img.complete && img.naturalWidth > 0) { ok++; } else { console.error('image not decoded: ' + img.alt); }
  }
  document.body.setAttribute('data-images-ok', String(ok));
});
"""


def _esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], numeric: Sequence[int] = ()) -> str:
    out = ["<table><thead><tr>", *(f"<th>{_esc(h)}</th>" for h in header), "</tr></thead><tbody>"]
    for row in rows:
        out.append("<tr>" + "".join(f'<td class="num">{_esc(v)}</td>' if k in numeric else f"<td>{_esc(v)}</td>"
                                    for k, v in enumerate(row)) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{_esc(alt)}" src="data:image/png;base64,{data}">'


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read(path: Path) -> dict[str, Any]:
    """Everything the page shows that is not a plot."""
    check_schedule_file(path)
    try:
        with h5py.File(path, "r") as f:
            axes = [a for a in str(f.attrs["axes"]).split(",") if a]
            info: dict[str, Any] = {
                "attrs": {k: str(f.attrs[k]) for k in ("model", "created", "schedgen_version", "format_version",
                                                       "config_sha256", "Conventions") if k in f.attrs},
                "config": str(f.attrs.get("config", "")),
                "axes": [(a, f[a][()], str(f[a].attrs.get("units", ""))) for a in axes],
                "feasible": f["trim/feasible"][()].astype(bool),
                "reasons": list(decode_strings(f["trim/reason"][()]).ravel()),
                "stages": {}, "loops": {}, "requirement": None,
            }
            for stage in ("design", "margins"):
                if stage in f:
                    a = f[stage].attrs
                    info["stages"][stage] = {k: str(a[k]) for k in ("created", "schedgen_version", "config_sha256") if k in a}
                    info["stages"][stage]["config"] = str(a.get("config", ""))
            if "margins" in f:
                a = f["margins"].attrs
                info["requirement"] = (float(a.get("gain_margin_requirement_db", np.nan)),
                                       float(a.get("phase_margin_requirement_deg", np.nan)))
                info["margin_setup"] = {k: str(a[k]) for k in ("actuators", "delays_s", "sensors", "sensor_delays_s", "disk_skew")
                                        if k in a}
            for name in (f["design"] if "design" in f else []):
                g = f["design"][name]
                loop = {"designed": int(g["designed"][()].sum()), "nodes": int(g["designed"].size),
                        "states": list(decode_strings(g["loop_state"][()])), "inputs": list(decode_strings(g["loop_input"][()])),
                        "outputs": list(decode_strings(g["loop_output"][()])), "failures": None}
                if "margins" in f and name in f["margins"]:
                    m = f["margins"][name]
                    loop["meets"] = int(m["meets_requirements"][()].sum())
                    loop["stable"] = int(m["stable"][()].sum())
                    loop["failures"] = list(decode_strings(m["failures"][()]))
                info["loops"][name] = loop
    except (OSError, KeyError, ValueError) as exc:
        raise ScheduleFileError(locked_message(path, exc, "report") or
                                f"report: '{path}' cannot be read (truncated or corrupt?): {type(exc).__name__}: {exc}") from None
    return info


def _failure_rows(lines: list[str], axes: Sequence[str]) -> list[list[str]]:
    """``"altitude 0, airspeed 150: input aileron: phase margin ..."`` -> columns."""
    rows = []
    for line in lines:
        where, _, what = line.partition(": ")
        values = {k: v for k, v in (part.strip().rsplit(" ", 1) for part in where.split(",") if " " in part.strip())}
        channel, _, text = what.partition(": ")
        if not text:  # "closed loop unstable"
            channel, text = "", what
        rows.append([*(values.get(a, "") for a in axes), channel, text])
    return rows


def write_report(path: str | Path, output: str | Path, loops: Sequence[str] | None = None,
                 at: Mapping[str, float] | None = None, failure_limit: int = 500) -> Path:
    """Write one self-contained HTML page about a schedule.

    Parameters
    ----------
    path : str or Path
        Schedule file (trim at least; designs and margins are shown when present).
    output : str or Path
        HTML file to write (atomically).
    loops : sequence of str, optional
        Loops to show (default: all).
    at : mapping of str to float, optional
        Also show the loops at this flight condition (Bode, Nichols, step responses).
    failure_limit : int
        Requirement failures listed per loop at most (the count is always given).

    Returns
    -------
    Path

    Raises
    ------
    SchedgenError
        matplotlib missing, unknown loop, or the output cannot be written.
    ScheduleFileError
        The file cannot be read.
    """
    file_name(output, "report")
    path, output = Path(path), Path(output)
    directory = output.parent if str(output.parent) else Path(".")
    if not directory.is_dir():
        raise SchedgenError(f"report: directory '{directory}' does not exist")
    if output.is_dir():
        raise SchedgenError(f"report: output '{output}' is a directory; give a file name such as {output / 'report.html'}")
    check_output(output, schedule_inputs(path), "report")  # before the (slow) plots: not the schedule, a device or read-only
    info = _read(path)
    names = list(info["loops"]) if loops is None else list(loops)
    unknown = [n for n in names if n not in info["loops"]]
    if unknown:
        raise SchedgenError(f"report: no loop(s) {unknown} in '{path}'; available loops: {list(info['loops'])}")
    if at and names:  # a point outside the grid (or a wrong axis) is refused before the (slow) plots
        import warnings

        from schedgen.schedule.lookup import open_schedule

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a filled hole is noted on the page, not here
            open_schedule(path).lookup(names[0], extrapolate="error", holes="nearest", **at)
    try:
        return _write_atomic(output, _page(path, info, names, at, directory, failure_limit), inputs=schedule_inputs(path))
    except OSError as exc:
        raise SchedgenError(f"report: cannot write '{output}': {exc.strerror or exc}") from None


def _page(path: Path, info: dict[str, Any], names: list[str], at: Mapping[str, float] | None, directory: Path,
          failure_limit: int) -> str:
    """The HTML text (plots rendered into a temporary directory beside the output)."""
    from schedgen import __version__
    from schedgen.export.plot import plot_schedule
    from schedgen.export.point import plot_point
    from schedgen.schedule.reasons import summarize_reasons

    axis_names = [a for a, _, _ in info["axes"]]
    with tempfile.TemporaryDirectory(prefix=".schedgen-report-", dir=directory) as tmp:
        pngs = {p.name: p for p in plot_schedule(path, tmp, names)}
        if at:
            pngs.update({p.name: p for p in plot_point(path, tmp, at, names, holes="nearest")})
        body = [f"<h1>schedgen report: {_esc(path.name)}</h1>",
                f'<p class="note">written by schedgen {_esc(__version__)}; model {_esc(info["attrs"].get("model", "?"))}; '
                f'schedule created {_esc(info["attrs"].get("created", "?"))}</p>']
        # --- summary
        feas = info["feasible"]
        body.append("<h2>Envelope</h2>")
        body.append(_table(["axis", "from", "to", "nodes", "unit"],
                           [[a, f"{v[0]:g}", f"{v[-1]:g}", len(v), u] for a, v, u in info["axes"]], numeric=(1, 2, 3)))
        body.append(f"<p>{int(feas.sum())} of {feas.size} grid nodes trim (feasible).</p>")
        reasons = summarize_reasons([r for r, ok in zip(info["reasons"], feas.ravel()) if not ok])
        if reasons:
            body.append(_table(["nodes", "why not feasible (numbers: range over the nodes)"],
                               [[c, t] for t, c in reasons], numeric=(0,)))
        body.append(_img(pngs["envelope.png"], "envelope map"))
        # --- loops
        req = info["requirement"]
        if info["loops"]:
            body.append("<h2>Loops</h2>")
            rows = []
            for n in names:
                lp = info["loops"][n]
                rows.append([n, ", ".join(lp["states"]), ", ".join(lp["inputs"]), ", ".join(lp["outputs"]),
                             f'{lp["designed"]}/{lp["nodes"]}',
                             f'{lp["meets"]}/{lp["designed"]}' if "meets" in lp else "no margins"])
            body.append(_table(["loop", "states", "inputs", "regulated outputs", "designed", "meet the margin requirement"],
                               rows))
            if req:
                body.append(f"<p>Requirement: gain margin &plusmn;{req[0]:g} dB, |phase margin| &ge; {req[1]:g} deg "
                            "(negative feedback; phase margin = angle(&minus;L) at |L| = 1). Margin setup: "
                            + "; ".join(f"{_esc(k)} {_esc(v)}" for k, v in info.get("margin_setup", {}).items()) + ".</p>")
        for n in names:
            lp = info["loops"][n]
            body.append(f"<h2>Loop '{_esc(n)}'</h2>")
            for key, alt in ((f"gains_{n}.png", "gains"), (f"margins_{n}.png", "margins"), (f"bode_{n}.png", "Bode"),
                             (f"nichols_{n}.png", "Nichols"), (f"step_{n}.png", "step responses")):
                if key in pngs:
                    body.append(f"<h3>{_esc(alt)}</h3>" + _img(pngs[key], f"loop {n}: {alt}"))
            fails = lp["failures"]
            if fails is None:
                continue
            body.append(f"<h3>Requirement failures</h3><p class=\"{'fail' if fails else 'ok'}\">"
                        f"{len(fails)} failed requirement(s) at {lp['designed'] - lp.get('meets', 0)} node(s)</p>")
            if fails:
                shown = fails[:failure_limit]
                body.append(_table([*axis_names, "break point and channel", "failure"], _failure_rows(shown, axis_names),
                                   numeric=tuple(range(len(axis_names)))))
                if len(fails) > failure_limit:
                    body.append(f'<p class="note">... and {len(fails) - failure_limit} more (all in /margins/{_esc(n)}/failures)</p>')
        # --- provenance
        body.append("<h2>Provenance</h2>")
        prov = [["file", str(path.resolve())], ["file SHA-256", _sha256(path)]]
        prov += [[f"root {k}", v] for k, v in info["attrs"].items()]
        for stage, a in info["stages"].items():
            prov += [[f"/{stage} {k}", v] for k, v in a.items() if k != "config"]
        body.append(_table(["what", "value"], prov))
        body.append("<h3>Configuration (root)</h3><pre>" + _esc(info["config"]) + "</pre>")
        for stage, a in info["stages"].items():
            if a.get("config", info["config"]) != info["config"]:
                body.append(f"<h3>Configuration used by /{stage}</h3><pre>" + _esc(a["config"]) + "</pre>")
        page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>schedgen report: {_esc(path.name)}</title><style>{_CSS}</style></head><body>"
                + "\n".join(body) + f"<script>{_SCRIPT}</script></body></html>\n")
    return page


def _write_atomic(output: Path, text: str, what: str = "report", inputs: Sequence[Path] = ()) -> Path:
    check_output(output, inputs, what)
    return atomic_text(output, text, inputs, what)

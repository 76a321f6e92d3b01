"""One loop at one flight condition: broken-loop Bode and Nichols plots at the plant input, and the
closed-loop step response against the reference model.

The loop-at-a-time responses ``L_i(jw)`` (:func:`schedgen.schedule.control.loop_at_a_time`) include
the ``[margins]`` actuators and delays, so the margins marked on them are those of the margins
stage (computed at this condition with :func:`schedgen.analysis.margins.compute_margins` on the
interpolated plant and gains). Sign convention: negative feedback; the channel's closed loop is
``L_i / (1 + L_i)``, the critical point is ``L_i = -1`` (0 dB, -180 deg), the phase margin is
``angle(-L_i)`` at ``|L_i| = 1`` and a gain margin ``-20 log10 |L_i|`` where ``L_i`` is real and
negative.

The step responses are linear (python-control on :attr:`ControlModels.closed_loop`, the ideal loop
of 30.28 without actuators). ``simulate`` is the hook for a nonlinear simulation: a callable
``simulate(models, t, command_index) -> {output name: response}`` whose responses (regulated
outputs ``y_<output>`` as deviations from trim) are drawn instead, e.g. from the ``simulate``
command family.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from schedgen.errors import SchedgenError
from schedgen.export.figures import plain_text

__all__ = ["plot_point", "linear_step", "point_margins", "StepSimulator"]

#: ``simulate(models, t, command_index) -> {output name: response over t}``.
StepSimulator = Callable[[Any, np.ndarray, int], Mapping[str, np.ndarray]]


def _spec(sched: Any) -> Any:
    """The ``[margins]`` of the stored configuration (ideal actuators when there is none)."""
    from schedgen.analysis.margins.spec import MarginsSpec
    from schedgen.config import parse_analysis
    from schedgen.schedule.file import read_envelope

    try:
        return parse_analysis(sched.config_text, read_envelope(sched.path))[1] if sched.config_text.strip() else MarginsSpec()
    except SchedgenError:
        return MarginsSpec()


def point_margins(models: Any, spec: Any) -> Any:
    """Margins of the interpolated loop at this condition.

    Parameters
    ----------
    models : ControlModels
        From :func:`schedgen.schedule.control.to_control`.
    spec : MarginsSpec
        Requirement, actuators, delays and sensors.

    Returns
    -------
    MarginResult
        One point.
    """
    from schedgen.analysis.margins import compute_margins

    g = models.gains
    return compute_margins(models.A_p[None], models.B_p[None], models.C_p[None], models.D_p[None], g.K_I[None],
                           g.K_Px[None], list(g.inputs), list(g.states), spec)


def linear_step(models: Any, t: np.ndarray, command: int) -> dict[str, np.ndarray]:
    """Unit step on one command of the linear closed loop.

    Parameters
    ----------
    models : ControlModels
        From :func:`schedgen.schedule.control.to_control`.
    t : numpy.ndarray
        Times, s.
    command : int
        Index of the command stepped.

    Returns
    -------
    dict of str to numpy.ndarray
        Every output of ``models.closed_loop`` by name, over ``t``.
    """
    import control as ct

    resp = ct.step_response(models.closed_loop, T=t, input=command)
    y = np.atleast_2d(np.squeeze(resp.outputs))
    return {name: y[k] for k, name in enumerate(models.closed_loop.output_labels)}


def _plain_log_ticks(ax: Any) -> None:
    """Decade labels as plain numbers (0.01, 1, 100): the default log formatter writes mathtext
    ('$\\mathdefault{10^{-2}}$'), which shows as that raw text with mathtext off (plain_text)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _frequencies(models: Any, spec: Any, wc: np.ndarray) -> np.ndarray:
    poles = np.abs(np.linalg.eigvals(models.A_p))
    poles = poles[poles > 0]
    lo = max(1e-4, (poles.min() if poles.size else 1.0) / 100.0)
    hi = max(1e2, (poles.max() if poles.size else 1.0) * 100.0)
    acts = [d.natural_frequency or (1.0 / d.time_constant if d.time_constant else 0.0) for d in spec.actuators.values()]
    if acts:
        hi = max(hi, 10.0 * max(acts))
    extra = wc[np.isfinite(wc) & (wc > 0)]
    if extra.size:  # show a decade either side of every gain crossover
        lo, hi = min(lo, extra.min() / 10.0), max(hi, extra.max() * 10.0)
    w = np.logspace(np.log10(lo), np.log10(hi), 3000)
    return np.unique(np.concatenate([w, extra]))


def _phase_crossings(L: np.ndarray, w: np.ndarray) -> list[tuple[float, float]]:
    """``(w, gain margin dB)`` where ``L`` crosses the negative real axis (sampled, linear refine)."""
    out = []
    im = L.imag
    for k in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        t = im[k] / (im[k] - im[k + 1])
        Lc = L[k] + t * (L[k + 1] - L[k])
        if Lc.real < 0:
            out.append((float(w[k] + t * (w[k + 1] - w[k])), float(-20.0 * np.log10(abs(Lc.real)))))
    return out


@plain_text
def plot_point(path: str | Path, outdir: str | Path, point: Mapping[str, float], loops: Sequence[str] | None = None,
               holes: str = "error", simulate: StepSimulator | None = None) -> list[Path]:
    """Write ``bode_<loop>.png``, ``nichols_<loop>.png`` and ``step_<loop>.png`` at ``point``.

    Parameters
    ----------
    path : str or Path
        Schedule file with designs.
    outdir : str or Path
        Directory for the PNG files (created if missing).
    point : mapping of str to float
        One value per grid axis, e.g. ``{"altitude": 10000.0, "airspeed": 500.0}``.
    loops : sequence of str, optional
        Loops to plot (default: all).
    holes : {"error", "nearest"}
        As in :meth:`schedgen.schedule.lookup.Schedule.lookup`.
    simulate : callable, optional
        Step simulator (module docstring); default :func:`linear_step`.

    Returns
    -------
    list of Path

    Raises
    ------
    SchedgenError
        matplotlib missing, unknown loop or axis, a point outside the grid, a hole at the point, or the
        file cannot be read.
    """
    from schedgen.export.figures import make_directory as _mkdir
    from schedgen.export.figures import matplotlib_classes, render_all, save_figure
    from schedgen.schedule.lookup import open_schedule

    Figure, _ = matplotlib_classes()
    sched = open_schedule(path)
    names = list(sched.loops) if loops is None else list(loops)
    for n in names:
        sched.loop(n)
    out = Path(outdir)
    _mkdir(out)
    spec = _spec(sched)
    where = ", ".join(f"{a} {point[a]:g} {sched.axis_units.get(a, '')}".rstrip() for a in sched.axes if a in point)
    sim = simulate or linear_step
    # every loop looked up before any figure is drawn: holes, lookup errors and a point outside the
    # grid fail first (outside it a clamped lookup would be drawn under the title of the point asked for)
    looked_up = {loop: sched.to_control(loop, holes=holes, extrapolate="error", **point) for loop in names}

    def draw(loop: str) -> list[Path]:
        written: list[Path] = []
        models = looked_up[loop]
        g = models.gains
        res = point_margins(models, spec)
        wc = res.input_crossover_rad_s[0]
        w = _frequencies(models, spec, wc)
        from schedgen.schedule.control import loop_at_a_time

        L = loop_at_a_time(models, w, spec)
        gm_req, pm_req = spec.requirements.gain_margin_db, spec.requirements.phase_margin_deg
        m = L.shape[1]
        # --- Bode
        fig = Figure(figsize=(6.0 * m, 6.5), layout="constrained")
        for i, ch in enumerate(g.inputs):
            mag = 20 * np.log10(np.abs(L[:, i]))
            phase = np.degrees(np.unwrap(np.angle(L[:, i])))
            axm = fig.add_subplot(2, m, i + 1)
            axp = fig.add_subplot(2, m, m + i + 1, sharex=axm)
            axm.semilogx(w, mag, color="tab:blue")
            axm.axhline(0.0, color="k", linewidth=0.8)
            axp.semilogx(w, phase, color="tab:blue")
            _plain_log_ticks(axp)  # sharex: axm's ticks too
            # the -180 deg lines (mod 360) within the phase range
            for k in range(int(np.floor((phase.min() + 180) / 360)), int(np.ceil((phase.max() + 180) / 360)) + 1):
                level = -180.0 + 360.0 * k
                if phase.min() - 60.0 <= level <= phase.max() + 60.0:
                    axp.axhline(level, color="k", linewidth=0.8, linestyle=":")
            pm, wci = res.input_pm_deg[0, i], wc[i]
            if np.isfinite(wci):
                ok = abs(pm) >= pm_req
                colour = "tab:green" if ok else "tab:red"
                axm.axvline(wci, color=colour, linestyle="--", linewidth=1)
                axp.axvline(wci, color=colour, linestyle="--", linewidth=1)
                axp.annotate(f"PM {pm:.1f} deg at {wci:.3g} rad/s\n(required |PM| >= {pm_req:g})", (wci, np.interp(wci, w, phase)),
                             textcoords="offset points", xytext=(6, 6), fontsize=7, color=colour)
            for wp, gm in _phase_crossings(L[:, i], w):
                ok = abs(gm) >= gm_req
                colour = "tab:green" if ok else "tab:red"
                axm.plot([wp, wp], [0.0, -gm], color=colour, linewidth=2)
                axm.annotate(f"GM {gm:+.1f} dB at {wp:.3g} rad/s", (wp, -gm), textcoords="offset points", xytext=(4, -10),
                             fontsize=7, color=colour)
            axm.set_title(f"L at input '{ch}' (loop at a time, others closed)", fontsize=9)
            axm.set_ylabel("|L| [dB]")
            axp.set_ylabel("arg L [deg]")
            axp.set_xlabel("frequency [rad/s]")
            for ax in (axm, axp):
                ax.grid(True, which="both", alpha=0.3)
        fig.suptitle(f"{Path(path).name}: loop '{loop}' broken at the plant input, {where}\nactuators and delays of "
                     f"[margins]; negative feedback, critical point L = -1 (0 dB, -180 deg)", fontsize=9)
        written.append(save_figure(fig, out / f"bode_{loop}.png"))
        # --- Nichols
        fig = Figure(figsize=(6.0 * m, 5.0), layout="constrained")
        for i, ch in enumerate(g.inputs):
            ax = fig.add_subplot(1, m, i + 1)
            mag = 20 * np.log10(np.abs(L[:, i]))
            phase = np.degrees(np.unwrap(np.angle(L[:, i])))
            ax.plot(phase, mag, color="tab:blue")
            centre = -180.0 + 360.0 * np.round((np.interp(0.0, mag[::-1], phase[::-1]) + 180.0) / 360.0) \
                if (mag.max() > 0 > mag.min()) else -180.0
            ax.plot([centre], [0.0], marker="+", markersize=14, color="k")
            # the requirement box around the critical point
            ax.add_patch(_box(centre, pm_req, gm_req))
            if np.isfinite(wc[i]):
                ph_c = np.interp(wc[i], w, phase)
                ok = abs(res.input_pm_deg[0, i]) >= pm_req
                ax.plot([ph_c], [0.0], "o", color="tab:green" if ok else "tab:red")
                ax.annotate(f"PM {res.input_pm_deg[0, i]:.1f} deg", (ph_c, 0.0), textcoords="offset points", xytext=(5, 5),
                            fontsize=7)
            for wp, gm in _phase_crossings(L[:, i], w):
                ph_p = np.interp(wp, w, phase)
                ax.plot([ph_p], [-gm], "s", color="tab:green" if abs(gm) >= gm_req else "tab:red")
                ax.annotate(f"GM {gm:+.1f} dB", (ph_p, -gm), textcoords="offset points", xytext=(5, -10), fontsize=7)
            ax.set_xlabel("arg L [deg]")
            ax.set_ylabel("|L| [dB]")
            ax.set_ylim(max(mag.min(), -60) - 5, min(mag.max(), 60) + 5)
            ax.set_title(f"Nichols, input '{ch}'; box: +-{gm_req:g} dB, +-{pm_req:g} deg around L = -1", fontsize=9)
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"{Path(path).name}: loop '{loop}', {where}", fontsize=9)
        written.append(save_figure(fig, out / f"nichols_{loop}.png"))
        # --- step responses
        ref_poles = np.linalg.eigvals(g.A_ref) if g.A_ref.size else np.array([-1.0])
        slow = np.abs(ref_poles.real).min() if np.any(ref_poles.real < 0) else 1.0
        t = np.linspace(0.0, float(np.clip(8.0 / slow, 2.0, 60.0)), 600)
        p = len(models.commands)
        fig = Figure(figsize=(6.0 * p, 4.2), layout="constrained")
        for k, cmd in enumerate(models.commands):
            ax = fig.add_subplot(1, p, k + 1)
            resp = sim(models, t, k)
            lin = linear_step(models, t, k) if simulate is not None else resp
            for j, y in enumerate(g.outputs):
                colour = f"C{j}"
                unit = g.units.get(y, "")
                ax.plot(t, resp[f"y_{y}"], color=colour, label=f"{y} [{unit}]" + (" (simulated)" if simulate else ""))
                ax.plot(t, lin[f"{y}_ref"], color=colour, linestyle="--", label=f"{y} reference model")
            ax.set_xlabel("time [s]")
            ax.set_title(f"unit step on {cmd} ({'simulation' if simulate else 'linear closed loop, 30.28'})", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(f"{Path(path).name}: loop '{loop}' closed-loop step responses\n(deviations from trim), {where}",
                     fontsize=9)
        written.append(save_figure(fig, out / f"step_{loop}.png"))
        return written

    # one job per loop; a caller's simulator stays in this process (it may hold state or threads)
    jobs = [functools.partial(draw, loop) for loop in names]
    results = render_all(jobs) if simulate is None else [job() for job in jobs]
    return [p for r in results for p in r]


def _box(centre: float, pm: float, gm: float) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((centre - pm, -gm), 2 * pm, 2 * gm, fill=True, alpha=0.12, color="tab:red", linewidth=0)

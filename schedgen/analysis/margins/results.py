"""What the margins stage returns: per-point margin arrays and the list of failed requirements."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FIELDS", "MarginFailure", "MarginResult"]

#: ``field -> (unit, long name)`` for every array of :class:`MarginResult` (for file writers).
FIELDS: dict[str, tuple[str, str]] = {
    "input_gm_lower_db": ("dB", "lower gain margin at the plant input, loop at a time"),
    "input_gm_upper_db": ("dB", "upper gain margin at the plant input, loop at a time"),
    "input_pm_deg": ("deg", "phase margin at the plant input, loop at a time"),
    "input_delay_margin_s": ("s", "delay margin at the plant input, loop at a time"),
    "input_crossover_rad_s": ("rad/s", "gain crossover frequency of the input phase margin"),
    "input_disk_margin": ("1", "disk margin alpha at the plant input, loop at a time"),
    "input_disk_gm_db": ("dB", "upper gain margin implied by the input disk margin"),
    "input_disk_pm_deg": ("deg", "phase margin implied by the input disk margin"),
    "output_gm_lower_db": ("dB", "lower gain margin at the measured plant states, loop at a time"),
    "output_gm_upper_db": ("dB", "upper gain margin at the measured plant states, loop at a time"),
    "output_pm_deg": ("deg", "phase margin at the measured plant states, loop at a time"),
    "output_delay_margin_s": ("s", "delay margin at the measured plant states, loop at a time"),
    "output_crossover_rad_s": ("rad/s", "gain crossover frequency of the output phase margin"),
    "output_disk_margin": ("1", "disk margin alpha at the measured plant states, loop at a time"),
    "output_disk_gm_db": ("dB", "upper gain margin implied by the output disk margin"),
    "output_disk_pm_deg": ("deg", "phase margin implied by the output disk margin"),
    "multiloop_input_disk_margin": ("1", "disk margin alpha at the plant input, all loops at once (mu upper bound)"),
    "multiloop_input_disk_gm_db": ("dB", "upper gain margin implied by the multiloop input disk margin"),
    "multiloop_input_disk_pm_deg": ("deg", "phase margin implied by the multiloop input disk margin"),
    "multiloop_output_disk_margin": ("1", "disk margin alpha at the measured states, all loops at once (mu upper bound)"),
    "multiloop_output_disk_gm_db": ("dB", "upper gain margin implied by the multiloop output disk margin"),
    "multiloop_output_disk_pm_deg": ("deg", "phase margin implied by the multiloop output disk margin"),
    "stable": ("1", "closed loop stable (1) or not (0; also 0 for undesigned points)"),
    "meets_requirements": ("1", "every input and output channel meets the gain and phase margin requirement"),
}



@dataclass(frozen=True)
class MarginFailure:
    """One failed requirement.

    Parameters
    ----------
    point : int
        Flat grid-point index.
    break_point : {"input", "output", "closed_loop"}
        Where the loop was broken (``"closed_loop"``: the closed loop is unstable).
    channel : str
        Input or state name (empty for ``"closed_loop"``).
    quantity : str
        ``"gm_lower_db"``, ``"gm_upper_db"``, ``"pm_deg"`` or ``"stability"``.
    value, required : float
        The margin found and the requirement it misses.
    frequency_rad_s : float
        Where the margin is measured: the gain crossover (``|L_i| = 1``) of a phase margin, the
        phase crossover (``L_i`` real negative) of a gain margin, 0 for a gain margin set at DC;
        NaN when not recorded.
    """

    point: int
    break_point: str
    channel: str
    quantity: str
    value: float
    required: float
    frequency_rad_s: float = float("nan")

    #: The sign conventions, said once where many failures are listed.
    CONVENTIONS = ("PM = 180 deg + arg L where |L| = 1, L the negative-feedback loop broken at the channel (others "
                   "closed); a gain margin is the loop gain scale, in dB, at which the closed loop goes unstable "
                   "(lower: a reduction, upper: an increase), at the phase crossover where L is real and negative")

    def __str__(self) -> str:
        return f"point {self.point}: " + self.describe()

    def describe(self, convention: bool = True) -> str:
        """The failure without its point: ``"input aileron: phase margin ... (short by ...)"``.

        Parameters
        ----------
        convention : bool
            Append the sign convention of the quantity (leave it out where
            :attr:`CONVENTIONS` is said once for a list).

        Returns
        -------
        str
        """
        if self.quantity == "stability":
            return "closed loop unstable"
        unit = "deg" if self.quantity == "pm_deg" else "dB"
        short = abs(abs(self.value) - abs(self.required))
        label = {"gm_lower_db": "lower gain margin", "gm_upper_db": "upper gain margin", "pm_deg": "phase margin"}[self.quantity]
        w = self.frequency_rad_s
        at = "" if w != w else (" at DC (0 rad/s)" if w == 0.0 else f" at {w:.3g} rad/s")
        if self.quantity == "pm_deg":
            req = f"|PM| >= {self.required:g}"
            rule = "PM = 180 deg + arg L where |L| = 1, L the negative-feedback loop broken at this channel"
        else:
            req = f"<= {self.required:g}" if self.quantity == "gm_lower_db" else f">= {self.required:g}"
            rule = ("loop gain scale, in dB, at which the closed loop goes unstable; "
                    f"{'lower: a gain reduction' if self.quantity == 'gm_lower_db' else 'upper: a gain increase'}")
        text = f"{self.break_point} {self.channel}: {label} {self.value:.2f} {unit}{at}, required {req} {unit} (short by {short:.2f} {unit}"
        return text + (f"; {rule})" if convention else ")")


@dataclass(frozen=True)
class MarginResult:
    """Margins of one loop over ``N`` points (``m`` inputs, ``n`` measured states).

    All arrays are float except ``stable`` and ``meets_requirements`` (int8). Per-channel arrays
    are ``(N, m)`` (``input_*``) or ``(N, n)`` (``output_*``), the rest ``(N,)``. See
    :data:`FIELDS` for units and descriptions. NaN rows are undesigned points.

    Parameters
    ----------
    input_gm_lower_db, input_gm_upper_db, input_pm_deg, input_delay_margin_s, input_crossover_rad_s : numpy.ndarray
        ``(N, m)`` loop-at-a-time margins broken at each plant input.
    input_disk_margin, input_disk_gm_db, input_disk_pm_deg : numpy.ndarray
        ``(N, m)`` loop-at-a-time disk margin at each plant input and the margins it implies.
    output_gm_lower_db, output_gm_upper_db, output_pm_deg, output_delay_margin_s, output_crossover_rad_s : numpy.ndarray
        ``(N, n)`` loop-at-a-time margins broken at each measured state.
    output_disk_margin, output_disk_gm_db, output_disk_pm_deg : numpy.ndarray
        ``(N, n)`` loop-at-a-time disk margin at each measured state.
    multiloop_input_disk_margin, multiloop_input_disk_gm_db, multiloop_input_disk_pm_deg : numpy.ndarray
        ``(N,)`` all-loops-at-once disk margin at the plant input (mu upper bound: conservative).
    multiloop_output_disk_margin, multiloop_output_disk_gm_db, multiloop_output_disk_pm_deg : numpy.ndarray
        ``(N,)`` all-loops-at-once disk margin at the measured states.
    stable : numpy.ndarray
        ``(N,)`` int8, 1 where the closed loop (with actuators, sensors, delays) is stable.
    meets_requirements : numpy.ndarray
        ``(N,)`` int8, 1 where every channel meets the gain and phase margin requirement.
    failures : list of MarginFailure
        Every failed requirement, point by point.
    """

    input_gm_lower_db: np.ndarray
    input_gm_upper_db: np.ndarray
    input_pm_deg: np.ndarray
    input_delay_margin_s: np.ndarray
    input_crossover_rad_s: np.ndarray
    input_disk_margin: np.ndarray
    input_disk_gm_db: np.ndarray
    input_disk_pm_deg: np.ndarray
    output_gm_lower_db: np.ndarray
    output_gm_upper_db: np.ndarray
    output_pm_deg: np.ndarray
    output_delay_margin_s: np.ndarray
    output_crossover_rad_s: np.ndarray
    output_disk_margin: np.ndarray
    output_disk_gm_db: np.ndarray
    output_disk_pm_deg: np.ndarray
    multiloop_input_disk_margin: np.ndarray
    multiloop_input_disk_gm_db: np.ndarray
    multiloop_input_disk_pm_deg: np.ndarray
    multiloop_output_disk_margin: np.ndarray
    multiloop_output_disk_gm_db: np.ndarray
    multiloop_output_disk_pm_deg: np.ndarray
    stable: np.ndarray
    meets_requirements: np.ndarray
    failures: list[MarginFailure]

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array field by name (the keys of :data:`FIELDS`)."""
        return {name: getattr(self, name) for name in FIELDS}

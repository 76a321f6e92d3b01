"""Closed-loop simulation of the scheduled law on the nonlinear model, batched over points (METHOD §7).

- :mod:`~schedgen.analysis.simulate.spec`: the ``[[simulate]]`` scenarios and ``[rate_limits]``;
- :mod:`~schedgen.analysis.simulate.points`: nodes, cell centres (trimmed there) or listed points;
- :mod:`~schedgen.analysis.simulate.integrate`: RK4 over one controller period, mapped over points;
- :mod:`~schedgen.analysis.simulate.core`: the sampled-data flight (:func:`fly`) and a scenario;
- :mod:`~schedgen.analysis.simulate.metrics`: rise, overshoot, settling, tracking, saturation;
- :mod:`~schedgen.analysis.simulate.grid`: every scenario of a configuration (the pipeline stage).

The law itself is :class:`schedgen.schedule.controller.ScheduledLaw`.
"""

from schedgen.analysis.simulate.core import (
    DIVERGENCE_BOUND,
    Flight,
    ScenarioResult,
    fly,
    simulate_scenario,
)
from schedgen.analysis.simulate.grid import simulate_envelope
from schedgen.analysis.simulate.integrate import PlantIntegrator, linear_plant
from schedgen.analysis.simulate.metrics import METRICS
from schedgen.analysis.simulate.points import ScenarioPoints, scenario_points
from schedgen.analysis.simulate.spec import (
    Requirements,
    Scenario,
    Signal,
    parse_rate_limits,
    parse_simulate,
)

__all__ = [
    "DIVERGENCE_BOUND",
    "METRICS",
    "Flight",
    "PlantIntegrator",
    "Requirements",
    "Scenario",
    "ScenarioPoints",
    "ScenarioResult",
    "Signal",
    "fly",
    "linear_plant",
    "parse_rate_limits",
    "parse_simulate",
    "scenario_points",
    "simulate_envelope",
    "simulate_scenario",
]

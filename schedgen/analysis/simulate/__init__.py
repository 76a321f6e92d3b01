"""Closed-loop simulation of the scheduled law on the nonlinear model, batched over points (METHOD §7).

- :mod:`~schedgen.analysis.simulate.spec`: the ``[[simulate]]`` scenarios and ``[rate_limits]``;
- :mod:`~schedgen.analysis.simulate.points`: nodes, cell centres (trimmed there) or listed points;
- :mod:`~schedgen.analysis.simulate.integrate`: RK4 over one controller period, mapped over points;
- :mod:`~schedgen.analysis.simulate.core`: the sampled-data flight (:func:`fly`) and a scenario;
- :mod:`~schedgen.analysis.simulate.metrics`: rise, overshoot, settling, tracking, saturation;
- :mod:`~schedgen.analysis.simulate.grid`: every scenario of a configuration (the pipeline stage).

The law itself is :class:`schedgen.schedule.controller.ScheduledLaw`.
"""

from __future__ import annotations

from schedgen._lazy import lazy_exports

# Names are imported on first use (PEP 562): parsing a config's [[simulate]] scenarios needs only
# ``spec``, not the simulator, the scheduled law and the lookup behind it.
_EXPORTS = {
    "DIVERGENCE_BOUND": "core", "Flight": "core", "ScenarioResult": "core", "fly": "core", "simulate_scenario": "core",
    "simulate_envelope": "grid", "PlantIntegrator": "integrate", "linear_plant": "integrate", "METRICS": "metrics",
    "ScenarioPoints": "points", "scenario_points": "points",
    "Requirements": "spec", "Scenario": "spec", "Signal": "spec", "parse_rate_limits": "spec", "parse_simulate": "spec",
}


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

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

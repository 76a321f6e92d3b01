"""Every ``[[simulate]]`` scenario of a configuration over a schedule: the simulation stage.

A stage function of in-memory objects (no files): the configuration (model, condition, trim
settings, actuators, rate limits, scenarios), the stored trims at the nodes and an open schedule.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from schedgen.analysis.simulate.core import ScenarioResult, simulate_scenario
from schedgen.analysis.simulate.points import scenario_points
from schedgen.errors import ConfigError

__all__ = ["simulate_envelope"]


def simulate_envelope(config: Any, env: Any, schedule: Any, scenarios: Sequence[Any] | None = None,
                      histories: Sequence[Any] | None = None, loops: Sequence[str] | None = None,
                      progress: Any = None) -> list[ScenarioResult]:
    """Fly every scenario (default: ``config.simulate``) with all loops of ``schedule`` together.

    Parameters
    ----------
    config : Config
        Model, condition, trim settings, ``[margins.actuators]``, ``[rate_limits]``.
    env : EnvelopeData
        Trims at the nodes (``where = "nodes"``).
    schedule : Schedule
    scenarios : sequence of Scenario, optional
    histories : sequence, optional
        Extra history points for every scenario (flat indices or axis-value dicts).
    loops : sequence of str, optional
        Loops to fly (default: all loops of the schedule).
    progress : callable, optional
        ``progress(scenario_name, samples_done, samples_total)``.

    Returns
    -------
    list of ScenarioResult
    """
    names = list(loops) if loops is not None else list(schedule.loops)
    for n in names:  # the law needs every loop's gains somewhere (else every lookup fails)
        L = schedule.loop(n)
        if not L.any_designed:
            example = next((str(r) for r in np.asarray(L.reason).ravel() if str(r)), "no reason stored")
            raise ConfigError(f"simulate: loop '{n}' has no designed point to fly (e.g. {example}); fix the loop's "
                              "[[design]] table, or skip the flights (schedgen run --no-simulate)")
    actuators = dict(config.margins.actuators) if config.margins is not None else {}

    models: dict[tuple[tuple[str, float], ...], Any] = {}

    def model_for(params: dict[str, float]) -> Any:
        # one model per parameter value for all scenarios: the compiled plant is cached per model
        fixed = {a.name: float(a.values[0]) for a in config.axes[2:]}
        key = tuple(sorted({**fixed, **params}.items()))
        if key not in models:
            models[key] = config.model(**dict(key))
        return models[key]

    from schedgen.analysis.simulate.uncertainty import per_controller

    out = []
    for sc0 in (config.simulate if scenarios is None else scenarios):
        pts = scenario_points(sc0, config, env, schedule, names, model_for)
        for sc in per_controller(sc0):  # baseline in <name>, adaptive in <name>_adaptive
            out.append(simulate_scenario(sc, schedule, model_for, pts, actuators, config.rate_limits, names,
                                         list(histories or []), progress))
    return out

"""Shipped scenarios run with the observer's ``[wind]`` fields changed (a helper of these tests)."""

from __future__ import annotations

import dataclasses

from aerowrench.experiments.runner import scenario_run
from aerowrench.experiments.scenarios import find_scenario, load_scenario
from aerowrench.sim import simulate


def run_with_wind(name: str, seed: int | None = None, compiled: bool = True, **wind):
    """The run of shipped scenario ``name`` (its own seed, or ``seed``) with the observer's ``[wind]``
    fields ``wind`` changed: the :class:`~aerowrench.sim.SimResult`."""
    _, run = scenario_run(load_scenario(find_scenario(name)), **({} if seed is None else {"seed": seed}))
    cfg = run["config"]
    obs = cfg.observer.model_copy(update={"wind": cfg.observer.wind.model_copy(update=wind)})
    run["config"] = dataclasses.replace(cfg, observer=obs)
    return simulate(**run, compiled=compiled)

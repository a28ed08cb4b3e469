"""Shipped scenarios run with the observer's ``[wind]`` fields changed (a helper of these tests)."""

from __future__ import annotations

import dataclasses

from aerowrench.experiments.runner import scenario_run
from aerowrench.experiments.scenarios import MismatchSpec, find_scenario, load_scenario
from aerowrench.sim import simulate


def run_with_wind(name: str, seed: int | None = None, compiled: bool = True, *,
                  mismatch: dict | None = None, validity: dict | None = None, **wind):
    """The run of shipped scenario ``name`` (its own seed, or ``seed``) with the observer's ``[wind]``
    fields ``wind`` changed (and its ``[validity]`` fields ``validity``; the plant perturbed by the
    ``[mismatch]`` fields ``mismatch``): the :class:`~aerowrench.sim.SimResult`."""
    sc = load_scenario(find_scenario(name))
    if mismatch:
        sc = sc.model_copy(update={"mismatch": MismatchSpec(**mismatch)})
    _, run = scenario_run(sc, **({} if seed is None else {"seed": seed}))
    cfg = run["config"]
    update = {"wind": cfg.observer.wind.model_copy(update=wind)}
    if validity:
        update["validity"] = cfg.observer.validity.model_copy(update=validity)
    run["config"] = dataclasses.replace(cfg, observer=cfg.observer.model_copy(update=update))
    return simulate(**run, compiled=compiled)

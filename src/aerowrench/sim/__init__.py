"""Simulation: the closed-loop harness, its log schema and the metrics of a run.

:mod:`~aerowrench.sim.harness` flies a vehicle (plant, sensors, estimator, detectors,
controller) through a trajectory and its disturbances and is the only place that holds the
ground truth (:func:`simulate`, :class:`SimConfig`, :class:`SimResult`);
:mod:`~aerowrench.sim.compiled` flies the same loop in one compiled call, for one vehicle or a
batch (:func:`~aerowrench.sim.compiled.simulate_batch`); :mod:`~aerowrench.sim.schema` names the
columns of the time logs (simulated runs and real-log estimates alike, also the input schema of
CSV/Parquet logs); :mod:`~aerowrench.sim.metrics` computes the SPEC §8 metrics from a log. The
harness, compiled and metrics names are loaded on first use.
"""

from __future__ import annotations

from .._lazy import lazy_names
from . import schema

#: public name -> submodule that defines it, loaded lazily by :func:`__getattr__` so that
#: :mod:`~aerowrench.sim.schema` (used by the log readers of :mod:`aerowrench.io`) stays cheap
_NAMES = {
    **dict.fromkeys(("SimConfig", "SimResult", "simulate"), "harness"),
    **dict.fromkeys(("compute_metrics", "edges", "recovery_time", "quiet_mask"), "metrics"),
    **dict.fromkeys(("simulate_batch", "simulate_compiled"), "compiled"),
}

__all__ = ["schema", *_NAMES]


__getattr__, __dir__ = lazy_names(__name__, _NAMES)

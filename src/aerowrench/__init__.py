"""aerowrench: external wrench estimation, contact detection and wrench-compensating control for multirotors.

Subpackages by role: :mod:`~aerowrench.plant` (the simulated vehicle and its disturbances),
:mod:`~aerowrench.aero` (aerodynamics, wind, the wind tunnel and the estimator's aero model),
:mod:`~aerowrench.control` (trajectories and the tracking controller),
:mod:`~aerowrench.estimation` (wrench and wind estimators), :mod:`~aerowrench.contact`
(detection and localisation), :mod:`~aerowrench.sim` (the harness, log schema, metrics),
:mod:`~aerowrench.experiments` (scenarios, runs, sweeps, the reproduction report),
:mod:`~aerowrench.io` (real flight logs) and :mod:`~aerowrench.plots`; beside them
:mod:`~aerowrench.vehicle`, :mod:`~aerowrench.rotations`, :mod:`~aerowrench.sensors` and the
command line :mod:`~aerowrench.cli`. Importing the package imports none of them.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("aerowrench")
except PackageNotFoundError:  # pragma: no cover - running from a source tree that is not installed
    __version__ = "0+unknown"

del PackageNotFoundError, version

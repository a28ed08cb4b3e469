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

#: The package version (pyproject.toml reads it from here; importlib.metadata would cost ~0.1 s at start-up).
__version__ = "0.1.0"

#: The public API: name -> module that defines it (imported on first use, so ``import aerowrench``
#: stays cheap and the command line starts fast).
_API = {
    # vehicles and measurements
    "VehicleParams": "vehicle", "get_preset": "vehicle", "PRESETS": "vehicle",
    "Measurement": "sensors", "SensorParams": "sensors", "SensorModel": "sensors",
    "PERFECT": "sensors", "REALISTIC": "sensors",
    # the online chain
    "Observer": "observer", "ObserverConfig": "observer", "Estimate": "observer",
    "load_observer_config": "observer",
    "EstimatorGains": "estimation.wrench", "WrenchEstimator": "estimation.wrench",
    "WindEstimator": "estimation.wind", "WindEstimatorParams": "estimation.wind",
    "EstimatorAeroModel": "aero.model",
    # simulation
    "simulate": "sim.harness", "SimConfig": "sim.harness", "SimResult": "sim.harness",
    "RigidBodyPlant": "plant.dynamics", "TrackingController": "control.tracking",
    "ControllerGains": "control.tracking",
    "load_scenario": "experiments.scenarios", "run_scenario": "experiments.runner",
    # recorded flights
    "read_log": "io", "estimate_log": "io.offline",
    # errors
    "AerowrenchError": "errors", "ParameterError": "errors", "LogError": "errors",
    "ScenarioError": "errors",
}

__all__ = ["__version__", *_API]


from ._lazy import lazy_names  # noqa: E402

__getattr__, __dir__ = lazy_names(__name__, _API)

"""Control: the reference trajectories and the tracking controller that flies them.

:mod:`~aerowrench.control.tracking` is the geometric tracking controller (SPEC §3) with
switchable compensation of the estimated external wrench, tilt limit and a sampled-loop
stability check (:class:`TrackingController`, :class:`ControllerGains`, the seed paper's
:data:`SEED_GAINS`); :mod:`~aerowrench.control.trajectories` the references it tracks: hover,
the seed's helix, a lemniscate and waypoints, with analytic position, velocity and acceleration.
"""

from __future__ import annotations

from .tracking import SEED_GAINS, ControllerGains, TrackingController, controller_step
from .trajectories import TRAJECTORIES, Helix, Hover, Lemniscate, Waypoints

__all__ = [
    # tracking
    "ControllerGains",
    "SEED_GAINS",
    "controller_step",
    "TrackingController",
    # trajectories
    "Hover",
    "Helix",
    "Lemniscate",
    "Waypoints",
    "TRAJECTORIES",
]

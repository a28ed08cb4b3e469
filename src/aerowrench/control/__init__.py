"""Control: the reference trajectories and the tracking controller that flies them.

:mod:`~aerowrench.control.tracking` is the geometric tracking controller (SPEC §3) with
switchable compensation of the estimated external wrench, tilt limit and a sampled-loop
stability check (:class:`TrackingController`, :class:`ControllerGains`, the seed paper's
:data:`SEED_GAINS`); :mod:`~aerowrench.control.trajectories` the references it tracks: hover,
the seed's helix, a lemniscate, waypoints and a circle flown then held, with analytic position,
velocity and acceleration.
"""

from __future__ import annotations

from . import tracking, trajectories
from .tracking import *  # noqa: F403  (re-exported: tracking.__all__)
from .trajectories import *  # noqa: F403  (re-exported: trajectories.__all__)

__all__ = [*tracking.__all__, *trajectories.__all__]

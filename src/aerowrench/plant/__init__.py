"""The plant: the simulated vehicle the harness flies, and the truth it reports.

:mod:`~aerowrench.plant.base` holds the :class:`Plant` interface and :class:`PlantTruth`;
:mod:`~aerowrench.plant.dynamics` the rigid-body equations and the built-in numba RK4 plant
(:class:`RigidBodyPlant`, with aerodynamics through ``aero=``);
:mod:`~aerowrench.plant.disturbances` the external forces, torques and payloads applied to it
(with their ground truth); :mod:`~aerowrench.plant.mujoco` the same vehicle in MuJoCo with real
contact (optional extra ``mujoco``: its names, :class:`MujocoPlant`, :class:`World`,
:class:`Wall`, ..., are loaded on first use, so importing this package never imports MuJoCo).
"""

from __future__ import annotations

from .._lazy import lazy_names
from . import base, disturbances, dynamics
from .base import *  # noqa: F403  (re-exported: base.__all__)
from .disturbances import *  # noqa: F403  (re-exported: disturbances.__all__)
from .dynamics import *  # noqa: F403  (re-exported: dynamics.__all__)

#: names of :mod:`aerowrench.plant.mujoco`, loaded on first use: MuJoCo is an optional extra
_MUJOCO_NAMES = ("MujocoPlant", "World", "Wall", "Pole", "Rod", "Cable", "build_mjcf", "ned_to_mj",
                 "mj_to_ned", "quat_ned_to_mj", "quat_mj_to_ned", "inertia_frd_to_flu", "INTEGRATORS")

__all__ = [*base.__all__, *disturbances.__all__, *dynamics.__all__, *_MUJOCO_NAMES]

__getattr__, __dir__ = lazy_names(__name__, dict.fromkeys(_MUJOCO_NAMES, "mujoco"))

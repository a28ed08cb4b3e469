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
from .base import Plant, PlantTruth
from .disturbances import (
    BandLimitedRandom,
    Box,
    Constant,
    DisturbanceSet,
    HalfSinePulse,
    Payload,
    PiecewiseLinear,
    PointForce,
    Product,
    Profile,
    Torque,
)
from .dynamics import (
    MAX_ITER_OBSERVE,
    MAX_ITER_STEP,
    RigidBodyPlant,
    aero_truth,
    external_wrench,
    hover_state,
    integrate,
    state_derivative,
)

#: names of :mod:`aerowrench.plant.mujoco`, loaded lazily by :func:`__getattr__`
_MUJOCO_NAMES = (
    "MujocoPlant",
    "World",
    "Wall",
    "Pole",
    "Rod",
    "Cable",
    "build_mjcf",
    "ned_to_mj",
    "mj_to_ned",
    "quat_ned_to_mj",
    "quat_mj_to_ned",
    "inertia_frd_to_flu",
    "INTEGRATORS",
)

__all__ = [
    # base
    "Plant",
    "PlantTruth",
    # dynamics
    "state_derivative",
    "external_wrench",
    "integrate",
    "RigidBodyPlant",
    "hover_state",
    "aero_truth",
    "MAX_ITER_STEP",
    "MAX_ITER_OBSERVE",
    # disturbances
    "Profile",
    "Constant",
    "Box",
    "HalfSinePulse",
    "PiecewiseLinear",
    "BandLimitedRandom",
    "Product",
    "PointForce",
    "Torque",
    "Payload",
    "DisturbanceSet",
    # mujoco (lazy)
    *_MUJOCO_NAMES,
]


__getattr__, __dir__ = lazy_names(__name__, dict.fromkeys(_MUJOCO_NAMES, "mujoco"))

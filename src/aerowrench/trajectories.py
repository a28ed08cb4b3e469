"""Reference trajectories: hover, the seed paper's helix, a lemniscate.

Each is a frozen dataclass whose ``sample(t)`` returns position (m),
velocity (m/s) and acceleration (m/s²) in the world NED frame, shapes
(..., 3) for ``t`` of shape (...), and the yaw (rad). All are analytic, so
their derivatives are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError

__all__ = ["Hover", "Helix", "Lemniscate", "TRAJECTORIES"]


def _stack(*c):
    return np.stack(np.broadcast_arrays(*c), axis=-1)


@dataclass(frozen=True)
class Hover:
    """Hold ``position`` (m, NED) at ``yaw`` (rad)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        p = np.broadcast_to(np.asarray(self.position, dtype=float), t.shape + (3,)).copy()
        z = np.zeros(t.shape + (3,))
        return p, z, z.copy(), np.full(t.shape, self.yaw)


@dataclass(frozen=True)
class Helix:
    """The seed's "spirale": ``(r(cos ωt - 1), r sin ωt, -(z0 + c t))`` in NED.

    Seed values: radius 1 m, ω = 1 rad/s, z0 = 0.2 m, climb c = 0.2 m/s
    (``p_d = (cos t - 1, sin t, 0.2 + t/5)`` in its z-up code).
    """

    radius: float = 1.0
    omega: float = 1.0
    z0: float = 0.2
    climb_rate: float = 0.2
    yaw: float = 0.0

    def __post_init__(self):
        if not self.radius >= 0:
            raise ParameterError("Helix.radius", f"must be >= 0, got {self.radius}")

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        r, w, c = self.radius, self.omega, self.climb_rate
        p = _stack(r * (np.cos(w * t) - 1), r * np.sin(w * t), -(self.z0 + c * t))
        v = _stack(-r * w * np.sin(w * t), r * w * np.cos(w * t), np.full(t.shape, -c))
        a = _stack(-r * w * w * np.cos(w * t), -r * w * w * np.sin(w * t), np.zeros(t.shape))
        return p, v, a, np.full(t.shape, self.yaw)


@dataclass(frozen=True)
class Lemniscate:
    """Figure-eight (lemniscate of Gerono) at constant altitude.

    ``x = a sin(ωt)``, ``y = (a/2) sin(2ωt)``, ``z = -altitude``, with
    ``ω = 2π/period``; starts at the origin of the figure.
    """

    a: float = 1.0
    period: float = 10.0
    altitude: float = 1.0
    yaw: float = 0.0

    def __post_init__(self):
        if not self.period > 0:
            raise ParameterError("Lemniscate.period", f"must be > 0 s, got {self.period}")

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        w = 2 * math.pi / self.period
        a = self.a
        p = _stack(a * np.sin(w * t), 0.5 * a * np.sin(2 * w * t), np.full(t.shape, -self.altitude))
        v = _stack(a * w * np.cos(w * t), a * w * np.cos(2 * w * t), np.zeros(t.shape))
        acc = _stack(-a * w * w * np.sin(w * t), -2 * a * w * w * np.sin(2 * w * t),
                     np.zeros(t.shape))
        return p, v, acc, np.full(t.shape, self.yaw)


TRAJECTORIES = {"hover": Hover, "helix": Helix, "lemniscate": Lemniscate}

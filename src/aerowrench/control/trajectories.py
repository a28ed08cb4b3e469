"""Reference trajectories: hover, the seed paper's helix, a lemniscate, smooth waypoints, a circle
flown for a while before holding.

Each is a frozen dataclass whose ``sample(t)`` returns position (m),
velocity (m/s) and acceleration (m/s²) in the world NED frame, shapes
(..., 3) for ``t`` of shape (...), and the yaw (rad). All are analytic, so
their derivatives are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["Hover", "Helix", "Lemniscate", "Waypoints", "Circle", "TRAJECTORIES"]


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


@dataclass(frozen=True)
class Waypoints:
    """Rest-to-rest moves through ``points`` (m, NED) reached at ``times`` (s), holding in between.

    Between consecutive waypoints the position follows the quintic
    ``p_k + (p_{k+1} - p_k)·(10s³ - 15s⁴ + 6s⁵)``, ``s = (t - t_k)/(t_{k+1} - t_k)``
    (zero velocity and acceleration at both ends); before ``times[0]`` and after
    ``times[-1]`` the first and last points are held. Used to fly into a wall or
    a pole and away again.
    """

    times: tuple[float, ...] = (0.0, 1.0)
    points: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    yaw: float = 0.0

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float)
        P = np.asarray(self.points, dtype=float)
        if t.ndim != 1 or len(t) < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ParameterError("Waypoints.times",
                                 f"must be finite and strictly increasing, got {self.times}")
        if P.shape != (len(t), 3) or not np.all(np.isfinite(P)):
            raise ParameterError("Waypoints.points", f"must be one finite (x, y, z) per time, got {P.shape}")

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        T = np.asarray(self.times, dtype=float)
        P = np.asarray(self.points, dtype=float)
        if len(T) == 1:
            p = np.broadcast_to(P[0], t.shape + (3,)).copy()
            z = np.zeros(t.shape + (3,))
            return p, z, z.copy(), np.full(t.shape, self.yaw)
        k = np.clip(np.searchsorted(T, t, side="right") - 1, 0, len(T) - 2)
        h = T[k + 1] - T[k]
        s = np.clip((t - T[k]) / h, 0.0, 1.0)
        inside = ((t > T[0]) & (t < T[-1]))[..., None]
        d = P[k + 1] - P[k]
        b = 10 * s**3 - 15 * s**4 + 6 * s**5
        db = (30 * s**2 - 60 * s**3 + 30 * s**4) / h
        ddb = (60 * s - 180 * s**2 + 120 * s**3) / h**2
        p = P[k] + d * b[..., None]
        v = np.where(inside, d * db[..., None], 0.0)
        a = np.where(inside, d * ddb[..., None], 0.0)
        return p, v, a, np.full(t.shape, self.yaw)


@dataclass(frozen=True)
class Circle:
    """A horizontal circle flown for ``duration`` (s) from ``start``, then a hold where it ends.

    The circle of ``radius`` r (m) passes through ``start`` (m, NED), its centre r south of it:
    ``p = start + (r (cos φ − 1), r sin φ, 0)``. The phase rate rises smoothly from 0 to
    ``omega`` (rad/s, positive: clockwise seen from above, north towards east) over ``ramp`` (s),
    holds, and falls back to 0 over the last ``ramp`` of ``duration`` (the smoothstep
    ``b(s) = 10s³ − 15s⁴ + 6s⁵`` of the rate: position, velocity and acceleration continuous); the
    phase reached is ``omega (duration − ramp)``. Afterwards the point reached is held. Flown in a
    steady wind it changes the airspeed in a known way, which makes the drag of the vehicle
    observable (docs/wind.md).
    """

    radius: float = 2.0
    omega: float = 1.0
    duration: float = 10.0
    ramp: float = 1.0
    start: tuple[float, float, float] = (0.0, 0.0, -1.0)
    yaw: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.radius) and self.radius >= 0):
            raise ParameterError("Circle.radius", f"must be >= 0 m, got {self.radius}")
        if not math.isfinite(self.omega):
            raise ParameterError("Circle.omega", f"must be finite, got {self.omega}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ParameterError("Circle.duration", f"must be > 0 s, got {self.duration}")
        if not (math.isfinite(self.ramp) and 0 < self.ramp <= self.duration / 2):
            raise ParameterError("Circle.ramp", f"must be > 0 s and at most half the duration "
                                 f"({self.duration / 2:g} s), got {self.ramp}")

    def phase(self, t):
        """Phase φ (rad), its rate and its second derivative at ``t`` (s), shape of ``t``."""
        t = np.asarray(t, dtype=float)
        w, tau, D = self.omega, self.ramp, self.duration
        tc = np.clip(t, 0.0, D)
        # the rate's smoothstep b on the ramps, and its integral B (B(1) = 1/2)
        su = np.clip(tc / tau, 0.0, 1.0)
        sd = np.clip((tc - (D - tau)) / tau, 0.0, 1.0)

        def b(s):
            return s**3 * (10 - 15 * s + 6 * s**2)

        def B(s):
            return s**4 * (2.5 - 3 * s + s**2)

        def db(s):
            return 30 * s**2 * (1 - s) ** 2

        inside = (t > 0.0) & (t < D)
        ph = w * (tau * B(su) + np.maximum(tc - tau, 0.0) - tau * B(sd))
        dph = np.where(inside, w * (b(su) - b(sd)), 0.0)
        ddph = np.where(inside, w * (db(su) - db(sd)) / tau, 0.0)
        return ph, dph, ddph

    def sample(self, t):
        t = np.asarray(t, dtype=float)
        r = self.radius
        ph, dph, ddph = self.phase(t)
        c, s = np.cos(ph), np.sin(ph)
        z = np.zeros(t.shape)
        p = _stack(r * (c - 1), r * s, z) + np.asarray(self.start, dtype=float)
        v = _stack(-r * s * dph, r * c * dph, z)
        a = _stack(-r * c * dph**2 - r * s * ddph, -r * s * dph**2 + r * c * ddph, z)
        return p, v, a, np.full(t.shape, self.yaw)


TRAJECTORIES = {"hover": Hover, "helix": Helix, "lemniscate": Lemniscate, "waypoints": Waypoints,
                "circle": Circle}

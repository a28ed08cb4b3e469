"""External disturbances with ground truth: point forces, torques, payloads, time profiles.

A disturbance is a vector (force in N or torque in N·m) times a scalar time
profile (unitless gain). Profiles are pure, vectorised functions of time
(``gain(t)`` for ``t`` of shape (N,)), so a run samples them for a whole
control period at once and any sample is reproducible from the scenario and
its seed alone.

Kinds: ``"contact"`` (a touch, push, tether: what a detector must find),
``"wind"`` (an aerodynamic force modelled as an applied force, as the seed
paper did), ``"payload"`` (gravity of an offset mass).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError

__all__ = [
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
]

KINDS = ("contact", "wind", "payload")


class Profile:
    """A scalar time profile ``gain(t)``; subclasses implement :meth:`__call__`."""

    def __call__(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def support(self) -> tuple[float, float]:
        """Time interval (s) outside which the gain is zero."""
        return (-math.inf, math.inf)


@dataclass(frozen=True)
class Constant(Profile):
    """Constant gain ``value`` at all times."""

    value: float = 1.0

    def __call__(self, t):
        return np.full(np.shape(t), float(self.value))


@dataclass(frozen=True)
class Box(Profile):
    """Gain 1 on ``start <= t < end`` (a step when ``end`` is infinite), 0 elsewhere.

    Parameters
    ----------
    start, end : float
        Seconds; ``end > start``.
    """

    start: float = 0.0
    end: float = math.inf

    def __post_init__(self):
        if not self.end > self.start:
            raise ParameterError("Box.end", f"must be after start ({self.start}), got {self.end}")

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return ((t >= self.start) & (t < self.end)).astype(float)

    def support(self):
        return (self.start, self.end)


@dataclass(frozen=True)
class HalfSinePulse(Profile):
    """Short impulsive push ``sin(π (t - start)/width)`` on ``[start, start + width)``.

    Its integral is ``2·width/π`` (s): a force vector ``F`` gives the impulse ``2 F width/π``.
    """

    start: float = 0.0
    width: float = 0.1

    def __post_init__(self):
        if not self.width > 0:
            raise ParameterError("HalfSinePulse.width", f"must be > 0 s, got {self.width}")

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        s = (t - self.start) / self.width
        return np.where((s >= 0) & (s < 1), np.sin(np.pi * np.clip(s, 0, 1)), 0.0)

    def support(self):
        return (self.start, self.start + self.width)


@dataclass(frozen=True)
class PiecewiseLinear(Profile):
    """Linear interpolation through ``(times, values)``; zero outside ``[times[0], times[-1]]``."""

    times: tuple[float, ...] = (0.0, 1.0)
    values: tuple[float, ...] = (1.0, 1.0)

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float)
        if t.ndim != 1 or len(t) < 2 or len(self.values) != len(t):
            raise ParameterError("PiecewiseLinear", "needs >= 2 times and as many values")
        if np.any(np.diff(t) <= 0):
            raise ParameterError("PiecewiseLinear.times", f"must increase strictly, got {self.times}")

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        v = np.interp(t, self.times, self.values)
        return np.where((t >= self.times[0]) & (t <= self.times[-1]), v, 0.0)

    def support(self):
        return (self.times[0], self.times[-1])


@dataclass(frozen=True)
class BandLimitedRandom(Profile):
    """Seeded band-limited random gain ``mean + std·x(t)`` on ``[start, end)``.

    ``x(t)`` is a sum of ``n_tones`` sinusoids with frequencies drawn uniformly
    in ``(0, cutoff_hz]`` and random phases, normalised to unit variance: its
    spectrum is flat up to the cutoff and empty above, and any sample depends
    only on ``t`` and the seed. ``clip`` bounds the gain to ``[lo, hi]``.
    """

    start: float = 0.0
    end: float = math.inf
    mean: float = 0.0
    std: float = 1.0
    cutoff_hz: float = 1.0
    seed: int = 0
    n_tones: int = 32
    clip: tuple[float, float] = (-math.inf, math.inf)
    _freq: np.ndarray = field(init=False, repr=False, compare=False)
    _phase: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not self.cutoff_hz > 0:
            raise ParameterError("BandLimitedRandom.cutoff_hz", f"must be > 0, got {self.cutoff_hz}")
        if not self.std >= 0:
            raise ParameterError("BandLimitedRandom.std", f"must be >= 0, got {self.std}")
        if not self.end > self.start:
            raise ParameterError("BandLimitedRandom.end", "must be after start")
        rng = np.random.default_rng(self.seed)
        object.__setattr__(self, "_freq", rng.uniform(0.0, self.cutoff_hz, self.n_tones))
        object.__setattr__(self, "_phase", rng.uniform(0.0, 2 * np.pi, self.n_tones))

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        x = np.sqrt(2.0 / self.n_tones) * np.cos(
            2 * np.pi * t[..., None] * self._freq + self._phase
        ).sum(-1)
        g = np.clip(self.mean + self.std * x, *self.clip)
        return np.where((t >= self.start) & (t < self.end), g, 0.0)

    def support(self):
        return (self.start, self.end)


@dataclass(frozen=True)
class Product(Profile):
    """Product of profiles (e.g. a random gain inside a box)."""

    factors: tuple[Profile, ...] = ()

    def __call__(self, t):
        out = np.ones(np.shape(t))
        for f in self.factors:
            out = out * f(t)
        return out

    def support(self):
        lo = max(f.support()[0] for f in self.factors)
        hi = min(f.support()[1] for f in self.factors)
        return (lo, hi)


def _vec3(name: str, v) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ParameterError(name, f"must be 3 finite numbers, got {v!r}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class PointForce:
    """A force ``vector·profile(t)`` (N) acting at body point ``point_B`` (m).

    Parameters
    ----------
    vector : 3 floats
        Force (N) at gain 1, in the world frame (``frame="W"``: e.g. a push
        from a fixed direction) or the body frame (``frame="B"``: e.g. a
        thrust fault on an arm).
    point_B : 3 floats
        Application point in the body frame (m), FRD about the CoM; the CoM
        itself for ``(0, 0, 0)``.
    profile : Profile
    frame : {"W", "B"}
    kind : {"contact", "wind", "payload"}
    """

    vector: tuple[float, float, float]
    point_B: tuple[float, float, float] = (0.0, 0.0, 0.0)
    profile: Profile = field(default_factory=Constant)
    frame: str = "W"
    kind: str = "contact"

    def __post_init__(self):
        object.__setattr__(self, "vector", _vec3("PointForce.vector", self.vector))
        object.__setattr__(self, "point_B", _vec3("PointForce.point_B", self.point_B))
        if self.frame not in ("W", "B"):
            raise ParameterError("PointForce.frame", f"must be 'W' or 'B', got {self.frame!r}")
        if self.kind not in KINDS:
            raise ParameterError("PointForce.kind", f"must be one of {KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Torque:
    """A pure torque ``vector·profile(t)`` (N·m) in the body frame."""

    vector: tuple[float, float, float]
    profile: Profile = field(default_factory=Constant)
    kind: str = "wind"

    def __post_init__(self):
        object.__setattr__(self, "vector", _vec3("Torque.vector", self.vector))
        if self.kind not in KINDS:
            raise ParameterError("Torque.kind", f"must be one of {KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Payload:
    """An offset point mass: its weight ``mass·g·e3`` (world) acting at ``point_B``.

    Its inertia and its own acceleration are neglected (a light, rigidly held
    load), so it adds weight and the constant torque ``point_B × Rᵀ(m g e3)``.
    """

    mass: float
    point_B: tuple[float, float, float]
    start: float = 0.0
    end: float = math.inf
    g: float = 9.81

    def __post_init__(self):
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ParameterError("Payload.mass", f"must be > 0 kg, got {self.mass!r}")
        object.__setattr__(self, "point_B", _vec3("Payload.point_B", self.point_B))

    def as_force(self) -> PointForce:
        """The payload as a world-frame point force."""
        return PointForce((0.0, 0.0, self.mass * self.g), self.point_B,
                          Box(self.start, self.end), "W", "payload")


class DisturbanceSet:
    """All disturbances of a run, sampled into the plant's input arrays.

    Parameters
    ----------
    items : sequence of PointForce, Torque or Payload
    """

    def __init__(self, items=()):
        forces, torques = [], []
        for it in items:
            if isinstance(it, Payload):
                forces.append(it.as_force())
            elif isinstance(it, PointForce):
                forces.append(it)
            elif isinstance(it, Torque):
                torques.append(it)
            else:
                raise ParameterError("disturbance", f"unsupported item {it!r}")
        self.forces = forces
        self.torques = torques
        self.P_B = np.array([f.point_B for f in forces], dtype=float).reshape(-1, 3)
        self._vec = np.array([f.vector for f in forces], dtype=float).reshape(-1, 3)
        self._is_W = np.array([f.frame == "W" for f in forces], dtype=bool)
        self.is_contact = np.array([f.kind == "contact" for f in forces], dtype=bool)
        self._tvec = np.array([t.vector for t in torques], dtype=float).reshape(-1, 3)
        self.torque_is_contact = np.array([t.kind == "contact" for t in torques], dtype=bool)

    def __len__(self) -> int:
        return len(self.forces) + len(self.torques)

    def sample(self, t: np.ndarray):
        """Plant inputs at times ``t`` (S,).

        Returns
        -------
        F_W, F_B : (S, D, 3) N;  M_B : (S, 3) N·m;  M_contact_B : (S, 3) N·m
        """
        t = np.asarray(t, dtype=float)
        S, D = t.shape[0], len(self.forces)
        gains = np.array([f.profile(t) for f in self.forces]).reshape(D, S).T  # (S, D)
        F = gains[..., None] * self._vec  # (S, D, 3)
        F_W = np.where(self._is_W[None, :, None], F, 0.0)
        F_B = np.where(self._is_W[None, :, None], 0.0, F)
        if self.torques:
            tg = np.array([q.profile(t) for q in self.torques]).T  # (S, Q)
            Mq = tg[..., None] * self._tvec
            M_B = Mq.sum(1)
            M_c = Mq[:, self.torque_is_contact].sum(1)
        else:
            M_B = np.zeros((S, 3))
            M_c = np.zeros((S, 3))
        return np.ascontiguousarray(F_W), np.ascontiguousarray(F_B), M_B, M_c

    def onsets(self, kind: str | None = None) -> list[float]:
        """Start times (s) of the disturbances of a kind (all kinds if None)."""
        out = []
        for it in [*self.forces, *self.torques]:
            if kind is None or it.kind == kind:
                out.append(it.profile.support()[0])
        return sorted(out)

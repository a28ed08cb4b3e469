"""Wind fields: the air-mass velocity ``w_wind_W(t)`` seen by the vehicle.

Conventions (SPEC §1, §5): SI units; world frame ``W`` is NED (x north, y east,
z down). Every field is a frozen dataclass, validated on creation (a
``ValueError`` names the offending field), with one method

    ``velocity_W(t) -> array (..., 3)``  [m/s, world NED]

vectorised over an array of times ``t`` (s) of any shape ``(...)``; a scalar
``t`` gives shape ``(3,)``. The wind is uniform in space (the vehicle is small
against the gust and turbulence length scales); the airspeed the vehicle
sees is ``v_r_W = v_W - velocity_W(t)``.

A positive z component is air moving *down* (a downdraft), as NED demands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov
from scipy.signal import lfilter

__all__ = [
    "WindField",
    "ConstantWind",
    "WindSteps",
    "OneMinusCosineGust",
    "SinusoidalWind",
    "SumWind",
    "DrydenTurbulence",
    "DRYDEN_W20_KNOTS",
    "dryden_length_scales",
    "dryden_sigmas",
]

_FT = 0.3048  # m per ft (exact)
_KNOT = 1852.0 / 3600.0  # m/s per knot (exact)


@runtime_checkable
class WindField(Protocol):
    """Anything with ``velocity_W(t) -> (..., 3)`` (m/s, world NED) for times ``t`` (s)."""

    def velocity_W(self, t: np.ndarray | float) -> np.ndarray: ...


# --------------------------------------------------------------------------- helpers


def _times(t: np.ndarray | float) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("t: times must be finite")
    return t


def _finite_scalar(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v}")
    return v


def _vec3(value: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a 3-vector of real numbers") from None
    if v.shape == ():
        raise ValueError(f"{name}: must be a 3-vector (shape (3,)), got a scalar")
    if v.shape != (3,):
        raise ValueError(f"{name}: must have shape (3,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: must be finite, got {v}")
    v.setflags(write=False)
    return v


def _set(obj: object, name: str, value: object) -> None:
    """Assign to a frozen dataclass field during ``__post_init__`` (normalisation)."""
    object.__setattr__(obj, name, value)


# --------------------------------------------------------------------------- simple fields


@dataclass(frozen=True)
class ConstantWind:
    """Steady, uniform wind given meteorologically.

    Parameters
    ----------
    speed : float
        Horizontal wind speed (m/s), ``>= 0``.
    direction_from_rad : float
        Direction the wind blows **from** (rad), the meteorological convention:
        clockwise from north seen from above, 0 = from north, pi/2 = from east.
        A wind from the north blows toward the south: ``velocity_W = (-speed, 0, .)``;
        a wind from the east blows toward the west: ``(0, -speed, .)``.
    vertical : float, default 0.0
        Vertical component (m/s) in NED: positive = air moving down (downdraft).

    Notes
    -----
    ``velocity_W = (-speed cos(dir), -speed sin(dir), vertical)``.
    """

    speed: float
    direction_from_rad: float
    vertical: float = 0.0

    def __post_init__(self) -> None:
        speed = _finite_scalar(self.speed, "speed")
        if speed < 0.0:
            raise ValueError(f"speed: must be >= 0 (use direction_from_rad for the sign), got {speed}")
        _set(self, "speed", speed)
        _set(
            self,
            "direction_from_rad",
            _finite_scalar(self.direction_from_rad, "direction_from_rad"),
        )
        _set(self, "vertical", _finite_scalar(self.vertical, "vertical"))

    @property
    def vector_W(self) -> np.ndarray:
        """The constant wind velocity, shape (3,), m/s, world NED."""
        d = self.direction_from_rad
        return np.array([-self.speed * math.cos(d), -self.speed * math.sin(d), self.vertical])

    def velocity_W(self, t: np.ndarray | float) -> np.ndarray:
        """Wind velocity at times ``t``.

        Parameters
        ----------
        t : array_like, shape (...), s

        Returns
        -------
        ndarray, shape (..., 3), m/s, world NED
        """
        t = _times(t)
        return np.broadcast_to(self.vector_W, t.shape + (3,)).copy()


@dataclass(frozen=True, eq=False)
class WindSteps:
    """Piecewise-constant wind: ``velocities[i]`` holds on ``times[i] <= t < times[i+1]``.

    Before ``times[0]`` the wind is zero; after ``times[-1]`` it stays at
    ``velocities[-1]`` (use a final zero row to end it).

    Parameters
    ----------
    times : array_like, shape (K,), s
        Switching times, strictly increasing, finite.
    velocities : array_like, shape (K, 3), m/s, world NED
        Wind velocity from each switching time on.

    Notes
    -----
    The stored arrays are read-only; equality is identity (``eq=False``)
    because the fields are arrays.
    """

    times: np.ndarray
    velocities: np.ndarray

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=float)
        vel = np.array(self.velocities, dtype=float)
        if times.ndim != 1 or times.size == 0:
            raise ValueError(f"times: must be a non-empty 1-D array, got shape {times.shape}")
        if not np.all(np.isfinite(times)):
            raise ValueError("times: must be finite")
        if np.any(np.diff(times) <= 0.0):
            raise ValueError("times: must be strictly increasing")
        if vel.shape != (times.size, 3):
            raise ValueError(
                f"velocities: must have shape (len(times), 3) = ({times.size}, 3), got {vel.shape}"
            )
        if not np.all(np.isfinite(vel)):
            raise ValueError("velocities: must be finite")
        times.setflags(write=False)
        vel.setflags(write=False)
        _set(self, "times", times)
        _set(self, "velocities", vel)

    def velocity_W(self, t: np.ndarray | float) -> np.ndarray:
        """Wind velocity at times ``t``.

        Parameters
        ----------
        t : array_like, shape (...), s

        Returns
        -------
        ndarray, shape (..., 3), m/s, world NED
        """
        t = _times(t)
        idx = np.searchsorted(self.times, t, side="right") - 1  # -1 before the first step
        table = np.vstack([np.zeros((1, 3)), self.velocities])
        return table[idx + 1]


@dataclass(frozen=True, eq=False)
class OneMinusCosineGust:
    """Discrete "1 - cosine" gust pulse.

    ``v(t) = amplitude_W / 2 * (1 - cos(2 pi (t - start) / duration))`` for
    ``start <= t <= start + duration``, zero otherwise. The gust rises from
    zero to its peak ``amplitude_W`` at ``start + duration/2`` and decays back
    to zero, with continuous velocity and acceleration at both ends.

    Parameters
    ----------
    start : float, s
        Time the gust begins.
    duration : float, s
        Total length of the pulse, ``> 0``.
    amplitude_W : array_like, shape (3,), m/s, world NED
        Peak gust velocity (vector: direction and magnitude).

    Notes
    -----
    This is the full 1-cosine pulse of the certification discrete gust
    (CS-25.341 / FAR 25.341: ``U = U_ds/2 (1 - cos(pi s / H))``, ``0 <= s <= 2H``,
    with gust gradient ``H`` = distance to the peak, here ``H = V * duration / 2``).
    MIL-F-8785C's discrete gust is the rising half only (``d_m = duration / 2``
    in time) followed by a hold at the peak; that ramp-and-hold shape is not
    provided here.
    """

    start: float
    duration: float
    amplitude_W: np.ndarray

    def __post_init__(self) -> None:
        _set(self, "start", _finite_scalar(self.start, "start"))
        duration = _finite_scalar(self.duration, "duration")
        if duration <= 0.0:
            raise ValueError(f"duration: must be > 0, got {duration}")
        _set(self, "duration", duration)
        _set(self, "amplitude_W", _vec3(self.amplitude_W, "amplitude_W"))

    def velocity_W(self, t: np.ndarray | float) -> np.ndarray:
        """Wind velocity at times ``t``.

        Parameters
        ----------
        t : array_like, shape (...), s

        Returns
        -------
        ndarray, shape (..., 3), m/s, world NED
        """
        t = _times(t)
        s = (t - self.start) / self.duration
        inside = (s >= 0.0) & (s <= 1.0)
        shape = np.where(inside, 0.5 * (1.0 - np.cos(2.0 * np.pi * s)), 0.0)
        return shape[..., None] * self.amplitude_W


@dataclass(frozen=True, eq=False)
class SinusoidalWind:
    """Mean wind plus a sinusoid per axis.

    ``v(t) = mean_W + amplitude_W * sin(2 pi frequency_hz t + phase)``.

    Parameters
    ----------
    mean_W : array_like, shape (3,), m/s, world NED
    amplitude_W : array_like, shape (3,), m/s, world NED
        Per-axis amplitude (may be negative or zero).
    frequency_hz : float, Hz (1/s)
        ``>= 0``. Hz is the one non-radian unit here: it is the frequency's name.
    phase : float or array_like shape (3,), rad, default 0.0
        Phase per axis (a scalar applies to all three).
    """

    mean_W: np.ndarray
    amplitude_W: np.ndarray
    frequency_hz: float
    phase: float | np.ndarray = 0.0

    def __post_init__(self) -> None:
        _set(self, "mean_W", _vec3(self.mean_W, "mean_W"))
        _set(self, "amplitude_W", _vec3(self.amplitude_W, "amplitude_W"))
        f = _finite_scalar(self.frequency_hz, "frequency_hz")
        if f < 0.0:
            raise ValueError(f"frequency_hz: must be >= 0, got {f}")
        _set(self, "frequency_hz", f)
        ph = np.array(self.phase, dtype=float)
        if ph.shape not in ((), (3,)):
            raise ValueError(f"phase: must be a scalar or shape (3,), got {ph.shape}")
        if not np.all(np.isfinite(ph)):
            raise ValueError("phase: must be finite")
        ph = np.broadcast_to(ph, (3,)).copy()
        ph.setflags(write=False)
        _set(self, "phase", ph)

    def velocity_W(self, t: np.ndarray | float) -> np.ndarray:
        """Wind velocity at times ``t``.

        Parameters
        ----------
        t : array_like, shape (...), s

        Returns
        -------
        ndarray, shape (..., 3), m/s, world NED
        """
        t = _times(t)
        arg = 2.0 * np.pi * self.frequency_hz * t[..., None] + self.phase
        return self.mean_W + self.amplitude_W * np.sin(arg)


@dataclass(frozen=True, eq=False)
class SumWind:
    """Superposition of wind fields: ``v(t) = sum_k components[k].velocity_W(t)``.

    Parameters
    ----------
    components : sequence of WindField, non-empty
        Each has ``velocity_W(t) -> (..., 3)`` (m/s, world NED). Stored as a tuple.
    """

    components: tuple[WindField, ...]

    def __post_init__(self) -> None:
        try:
            comps = tuple(self.components)
        except TypeError:
            raise ValueError("components: must be a sequence of wind fields") from None
        if not comps:
            raise ValueError("components: must contain at least one wind field")
        for i, c in enumerate(comps):
            if not callable(getattr(c, "velocity_W", None)):
                raise ValueError(f"components: item {i} ({type(c).__name__}) has no velocity_W(t)")
        _set(self, "components", comps)

    def velocity_W(self, t: np.ndarray | float) -> np.ndarray:
        """Wind velocity at times ``t``.

        Parameters
        ----------
        t : array_like, shape (...), s

        Returns
        -------
        ndarray, shape (..., 3), m/s, world NED
        """
        t = _times(t)
        total = np.zeros(t.shape + (3,))
        for c in self.components:
            total = total + c.velocity_W(t)
        return total


# --------------------------------------------------------------------------- Dryden

#: W20 (wind speed at 20 ft) of the named low-altitude turbulence intensities, knots
#: (MIL-F-8785C §3.7.2.2 / MIL-HDBK-1797 Fig. 258: light 15 kt, moderate 30 kt, severe 45 kt).
DRYDEN_W20_KNOTS: dict[str, float] = {"light": 15.0, "moderate": 30.0, "severe": 45.0}

_H_MIN_FT = 10.0  # the low-altitude model's lower limit
_H_MAX_FT = 1000.0  # ... and its upper limit


def _dryden_h_ft(altitude_m: float) -> float:
    h = _finite_scalar(altitude_m, "altitude_m")
    if h <= 0.0:
        raise ValueError(f"altitude_m: must be > 0, got {h}")
    h_ft = h / _FT
    if h_ft > _H_MAX_FT * (1 + 1e-12):
        raise ValueError(
            f"altitude_m: the low-altitude Dryden model holds up to 1000 ft (304.8 m), got {h} m; "
            "the medium/high-altitude model is not implemented"
        )
    return max(h_ft, _H_MIN_FT)


def dryden_length_scales(altitude_m: float) -> tuple[float, float, float]:
    """Low-altitude Dryden turbulence length scales (MIL-F-8785C §3.7.2.3).

    With ``h`` the altitude in **feet** (clamped to >= 10 ft, the model's lower limit):

        L_w = h,    L_u = L_v = h / (0.177 + 0.000823 h)^1.2      [ft]

    MIL-HDBK-1797 writes the same spectra with ``2 L_v = L_u`` and ``2 L_w = h``;
    the transfer functions are rewritten accordingly, so the turbulence is the same.

    Parameters
    ----------
    altitude_m : float, m
        Height above ground, ``0 < h <= 304.8`` m (1000 ft).

    Returns
    -------
    (L_u, L_v, L_w) : floats, m
    """
    h = _dryden_h_ft(altitude_m)
    L_uv = h / (0.177 + 0.000823 * h) ** 1.2
    return (L_uv * _FT, L_uv * _FT, h * _FT)


def dryden_sigmas(altitude_m: float, w20: float) -> tuple[float, float, float]:
    """Low-altitude Dryden turbulence intensities (MIL-F-8785C §3.7.2.3).

        sigma_w = 0.1 W20,    sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

    with ``h`` in feet (clamped to >= 10 ft) and ``W20`` the wind speed at 20 ft.

    Parameters
    ----------
    altitude_m : float, m
        Height above ground, ``0 < h <= 304.8`` m.
    w20 : float, m/s
        Wind speed at 20 ft (6.1 m), ``>= 0``; see :data:`DRYDEN_W20_KNOTS` (knots)
        for the light / moderate / severe values.

    Returns
    -------
    (sigma_u, sigma_v, sigma_w) : floats, m/s
    """
    h = _dryden_h_ft(altitude_m)
    w20 = _finite_scalar(w20, "w20")
    if w20 < 0.0:
        raise ValueError(f"w20: must be >= 0, got {w20}")
    s_w = 0.1 * w20
    s_uv = s_w / (0.177 + 0.000823 * h) ** 0.4
    return (s_uv, s_uv, s_w)


class _Order2Filter:
    """Exact discretisation of ``(1 + sqrt(3) T s) / (1 + T s)^2`` driven by white noise.

    Realised as two cascaded first-order lags ``x1 = n/(1+Ts)``, ``x2 = x1/(1+Ts)``
    with output ``y = sqrt(3) x1 + (1 - sqrt(3)) x2``; the discrete process noise
    covariance comes from Van Loan's method and the output gain makes the
    stationary variance exactly ``sigma**2``.
    """

    def __init__(self, T: float, dt: float, sigma: float) -> None:
        A = np.array([[-1.0 / T, 0.0], [1.0 / T, -1.0 / T]])
        B = np.array([[1.0 / T], [0.0]])
        # Van Loan: expm([[-A, B B^T], [0, A^T]] dt) = [[., Phi^-1 Q], [0, Phi^T]]
        M = np.zeros((4, 4))
        M[:2, :2] = -A
        M[:2, 2:] = B @ B.T
        M[2:, 2:] = A.T
        E = expm(M * dt)
        Phi = E[2:, 2:].T
        Q = Phi @ E[:2, 2:]
        Q = 0.5 * (Q + Q.T)
        P = solve_discrete_lyapunov(Phi, Q)
        C = np.array([math.sqrt(3.0), 1.0 - math.sqrt(3.0)])
        var = float(C @ P @ C)
        self.a = float(Phi[0, 0])  # exp(-dt/T)
        self.b = float(Phi[1, 0])  # (dt/T) exp(-dt/T)
        self.G = _sqrtm_psd(Q)  # e_k = G n_k
        self.P_sqrt = _sqrtm_psd(P)
        self.C = C * (sigma / math.sqrt(var)) if var > 0.0 else C * 0.0


def _sqrtm_psd(S: np.ndarray) -> np.ndarray:
    """A factor ``L`` with ``L L^T = S`` for a symmetric PSD ``S`` (robust near singularity)."""
    w, V = np.linalg.eigh(S)
    return V * np.sqrt(np.clip(w, 0.0, None))


@dataclass(frozen=True, eq=False)
class DrydenTurbulence:
    """Mean wind plus Dryden turbulence, MIL-F-8785C / MIL-HDBK-1797 low altitude.

    The turbulence is a frozen spatial field (Taylor's hypothesis) swept past
    the vehicle at ``airspeed`` V, so spatial scales ``L`` become time
    constants ``T = L / V``. The shaping filters (white noise in, velocity out)
    are, in MIL-F-8785C form,

        H_u(s) = sigma_u sqrt(2 L_u / (pi V))          / (1 + (L_u/V) s)
        H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v/V) s) / (1 + (L_v/V) s)^2
        H_w(s) = sigma_w sqrt(L_w / (pi V)) (1 + sqrt(3) (L_w/V) s) / (1 + (L_w/V) s)^2

    (``|H(j omega)|^2`` is the one-sided Dryden spectrum, whose integral over
    ``omega >= 0`` is ``sigma^2``), with the length scales of
    :func:`dryden_length_scales` and intensities of :func:`dryden_sigmas`.
    Their autocorrelations are ``R_u(tau) = sigma_u^2 exp(-V tau / L_u)`` and
    ``R_v(tau) = sigma_v^2 (1 - V tau / (2 L_v)) exp(-V tau / L_v)`` (same for w).

    Realisation: each filter is discretised *exactly* on the grid ``t_k = k dt``
    (the exact transition matrix and process-noise covariance of the continuous
    filter under continuous white noise, Van Loan's method; no Euler step or
    zero-order hold), started in its stationary distribution and driven by
    seeded Gaussian white noise, so grid samples have exactly the Dryden
    variance and autocorrelation; between grid points the velocity is linearly
    interpolated. The record is kept in memory (24 bytes per grid step: one
    hour at dt = 0.01 s is ~9 MB).
    The record is generated lazily, in fixed blocks, up to the largest time
    asked so far; block ``b`` draws its noise from
    ``SeedSequence(seed, spawn_key=(b,))``, so the series depends only on
    ``seed`` and ``dt`` and not on how or in which order ``t`` is queried.

    Axes: ``u`` (longitudinal) lies along the horizontal mean-wind direction
    (north if the mean wind is calm), ``v`` (lateral) is horizontal, 90 deg
    clockwise from ``u`` seen from above (``e3 x e_u``), and ``w`` is down (+z NED).

    Parameters
    ----------
    mean_W : array_like, shape (3,), m/s, world NED
        Mean wind the turbulence is added to.
    intensity : {'light', 'moderate', 'severe'} or float or array_like shape (3,)
        A named intensity uses ``W20`` = 15, 30, 45 knots (7.72, 15.43, 23.15 m/s)
        in :func:`dryden_sigmas`. A float is ``sigma_w`` (m/s), with ``sigma_u =
        sigma_v`` from the MIL ratio at ``altitude_m``. A 3-sequence is
        ``(sigma_u, sigma_v, sigma_w)`` (m/s) directly. All ``>= 0``.
    altitude_m : float, m, default 10.0
        Height above ground, ``0 < h <= 304.8`` m (formulas use ``max(h, 10 ft)``).
    airspeed : float or None, m/s, default None
        Speed V at which the frozen field passes the vehicle (its speed
        relative to the air mass). ``None`` uses the horizontal mean-wind
        speed ``|mean_W[:2]|`` (a hovering vehicle). Must end up ``> 0``.
    seed : int, default 0
        Seed of the white noise (non-negative).
    dt : float, s, default 0.01
        Generation grid step, ``> 0``; choose it well below ``min(L)/V``.

    Attributes
    ----------
    sigma_uvw : ndarray, shape (3,), m/s
        ``(sigma_u, sigma_v, sigma_w)`` in use.
    length_scales_uvw : ndarray, shape (3,), m
        ``(L_u, L_v, L_w)``.
    time_constants_uvw : ndarray, shape (3,), s
        ``L / V``.
    """

    mean_W: np.ndarray
    intensity: str | float | Sequence[float] = "light"
    altitude_m: float = 10.0
    airspeed: float | None = None
    seed: int = 0
    dt: float = 0.01
    sigma_uvw: np.ndarray = field(init=False, repr=False)
    length_scales_uvw: np.ndarray = field(init=False, repr=False)
    time_constants_uvw: np.ndarray = field(init=False, repr=False)
    _axes_W: np.ndarray = field(init=False, repr=False)
    _cache: dict = field(init=False, repr=False)

    _BLOCK = 4096  # samples per generation block

    def __post_init__(self) -> None:
        mean = _vec3(self.mean_W, "mean_W")
        _set(self, "mean_W", mean)
        L = np.array(dryden_length_scales(self.altitude_m))
        _set(self, "altitude_m", float(self.altitude_m))

        inten = self.intensity
        if isinstance(inten, str):
            key = inten.lower()
            if key not in DRYDEN_W20_KNOTS:
                raise ValueError(
                    f"intensity: must be one of {sorted(DRYDEN_W20_KNOTS)} or a number, got {inten!r}"
                )
            sig = np.array(dryden_sigmas(self.altitude_m, DRYDEN_W20_KNOTS[key] * _KNOT))
            _set(self, "intensity", key)
        else:
            arr = np.array(inten, dtype=float) if not isinstance(inten, bool) else None
            if arr is None or arr.shape not in ((), (3,)):
                raise ValueError(
                    "intensity: must be 'light'|'moderate'|'severe', a float sigma_w (m/s) "
                    f"or (sigma_u, sigma_v, sigma_w), got {inten!r}"
                )
            if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
                raise ValueError(f"intensity: sigmas must be finite and >= 0, got {inten!r}")
            if arr.shape == ():
                ratio = dryden_sigmas(self.altitude_m, 1.0)
                sig = float(arr) * np.array(ratio) / ratio[2]
                _set(self, "intensity", float(arr))
            else:
                sig = arr
                _set(self, "intensity", tuple(float(s) for s in arr))

        if self.airspeed is None:
            V = float(np.hypot(mean[0], mean[1]))
            if V <= 0.0:
                raise ValueError(
                    "airspeed: None uses the horizontal mean-wind speed, which is zero here; "
                    "give airspeed > 0 (the frozen-turbulence field needs a passing speed)"
                )
        else:
            V = _finite_scalar(self.airspeed, "airspeed")
            if V <= 0.0:
                raise ValueError(f"airspeed: must be > 0, got {V}")
            _set(self, "airspeed", V)

        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ValueError(f"seed: must be an int, got {self.seed!r}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        _set(self, "seed", int(self.seed))
        dt = _finite_scalar(self.dt, "dt")
        if dt <= 0.0:
            raise ValueError(f"dt: must be > 0, got {dt}")
        _set(self, "dt", dt)

        horiz = mean[:2]
        n = float(np.hypot(*horiz))
        e_u = np.array([horiz[0] / n, horiz[1] / n, 0.0]) if n > 1e-12 else np.array([1.0, 0.0, 0.0])
        e_v = np.array([-e_u[1], e_u[0], 0.0])
        e_w = np.array([0.0, 0.0, 1.0])
        axes = np.stack([e_u, e_v, e_w])  # rows: unit vectors of u, v, w in W
        T = L / V
        for name, val in (
            ("sigma_uvw", sig),
            ("length_scales_uvw", L),
            ("time_constants_uvw", T),
            ("_axes_W", axes),
        ):
            val = np.array(val, dtype=float)
            val.setflags(write=False)
            _set(self, name, val)
        _set(self, "_cache", {})

    # ---- generation -------------------------------------------------------

    def _rng(self, block: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(block,)))

    def _init(self) -> dict:
        c = self._cache
        if c:
            return c
        dt = self.dt
        s_u, s_v, s_w = (float(s) for s in self.sigma_uvw)
        T_u, T_v, T_w = (float(s) for s in self.time_constants_uvw)
        a_u = math.exp(-dt / T_u)
        f_v = _Order2Filter(T_v, dt, s_v)
        f_w = _Order2Filter(T_w, dt, s_w)
        n0 = self._rng(0).standard_normal(5)  # block 0: the stationary initial state
        c.update(
            a_u=a_u,
            g_u=s_u * math.sqrt(max(0.0, 1.0 - a_u * a_u)),
            f=(f_v, f_w),
            x_u=s_u * n0[0],
            x_v=f_v.P_sqrt @ n0[1:3],
            x_w=f_w.P_sqrt @ n0[3:5],
            blocks=[],
            n=0,  # samples generated so far
            record=np.zeros((0, 3)),
        )
        return c

    def _extend(self, n_needed: int) -> np.ndarray:
        """Make sure grid samples ``0 .. n_needed-1`` exist; return the (u, v, w) record."""
        c = self._init()
        while c["n"] < n_needed:
            b = len(c["blocks"]) + 1
            N = self._BLOCK
            z = self._rng(b).standard_normal((N, 5))
            out = np.empty((N, 3))
            # u: first-order Gauss-Markov, x_{k+1} = a x_k + g n_k, samples x_k (k = 0..N-1)
            a, g = c["a_u"], c["g_u"]
            xu = lfilter([g], [1.0, -a], z[:, 0], zi=[a * c["x_u"]])[0]  # x_1 .. x_N
            out[:, 0] = np.concatenate([[c["x_u"]], xu[:-1]])
            c["x_u"] = xu[-1]
            for j, (key, f, cols) in enumerate((("x_v", c["f"][0], (1, 2)), ("x_w", c["f"][1], (3, 4)))):
                x0 = c[key]
                e = z[:, cols] @ f.G.T  # (N, 2) process noise
                x1 = lfilter([1.0], [1.0, -f.a], e[:, 0], zi=[f.a * x0[0]])[0]  # x1_1..x1_N
                x1_k = np.concatenate([[x0[0]], x1[:-1]])  # x1_0..x1_{N-1}
                x2 = lfilter([1.0], [1.0, -f.a], f.b * x1_k + e[:, 1], zi=[f.a * x0[1]])[0]
                x2_k = np.concatenate([[x0[1]], x2[:-1]])
                out[:, 1 + j] = f.C[0] * x1_k + f.C[1] * x2_k
                c[key] = np.array([x1[-1], x2[-1]])
            c["blocks"].append(out)
            c["n"] += N
        if c["record"].shape[0] != c["n"]:
            c["record"] = np.concatenate(c["blocks"])
        return c["record"]

    def turbulence_uvw(self, t: np.ndarray | float) -> np.ndarray:
        """Turbulence components ``(u, v, w)`` along the turbulence axes (see class doc).

        Parameters
        ----------
        t : array_like, shape (...), s, ``>= 0``

        Returns
        -------
        ndarray, shape (..., 3), m/s
        """
        t = _times(t)
        if np.any(t < 0.0):
            raise ValueError("t: Dryden turbulence is defined for t >= 0")
        k = t / self.dt
        i0 = np.floor(k).astype(np.int64)
        frac = (k - i0)[..., None]
        n_needed = int(i0.max()) + 2 if t.size else 1
        rec = self._extend(n_needed)
        return rec[i0] * (1.0 - frac) + rec[i0 + 1] * frac

    def velocity_W(self, t: np.ndarray | float) -> np.ndarray:
        """Mean wind plus turbulence at times ``t``.

        Parameters
        ----------
        t : array_like, shape (...), s, ``>= 0``

        Returns
        -------
        ndarray, shape (..., 3), m/s, world NED
        """
        return self.mean_W + self.turbulence_uvw(t) @ self._axes_W

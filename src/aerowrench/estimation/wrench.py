"""External wrench estimators (SPEC §4): momentum-based, acceleration-based, hybrid.

All three estimate ``(f_ext_W, m_ext_B)`` -- force in the world frame (N) at
the CoM and torque about the CoM in the body frame (N·m) -- from
:class:`~aerowrench.sensors.Measurement` samples and the rotor model only.
Each is a first-order filter of the true wrench, ``dτ̂/dt = K (τ_ext - τ̂)``,
so a step is reached to 63 % after ``1/K`` seconds.

Discretisation (stated once, used by all): over a sample interval the filter
input is held constant and the filter is integrated exactly (zero-order
hold), ``τ̂_k = τ̂_{k-1} + α (u_k - τ̂_{k-1})`` with ``α = 1 - exp(-K dt)``.
The input ``u_k`` differs:

- momentum-based (seed eq. 10-11, corrected): the momentum balance over the
  interval, ``u_k = (p_k - p_{k-1})/dt - ½(κ_k + κ_{k-1})`` with the generalised
  momentum ``p = (m v_W, J w_B)`` and the known terms
  ``κ = (m g e3 + R_WB f_B, m_B - w_B × J w_B)`` (trapezoidal rule). This is
  algebraically the residual ``r = K'[p - p(0) - ∫(κ + r)]`` of eq. 10 with
  ``K' = α/dt`` (tests/estimation/test_estimation.py shows the identity);
- acceleration-based (eq. 12): ``u_k`` from the accelerometer for the force,
  ``R_WB (m a_B - f_B)``, and from a backward difference of the gyro for the
  torque, ``J (w_k - w_{k-1})/dt + w × J w - m_B`` at the current sample;
- hybrid (Tomić 2017, seed eq. 13): accelerometer force, momentum torque.

The force filter runs in the world frame, so a world-fixed push is not
smeared by yaw motion. ``f_B`` and ``m_B`` come from the measured rotor speeds
through the rotor model (:func:`aerowrench.vehicle.rotor_wrench`). An optional
known wrench ``(f_W, m_B)`` of the sample (an aerodynamic model's prediction, say)
adds to the known terms, so the estimate is the unmodelled remainder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._choices import ESTIMATORS
from ..errors import ParameterError
from ..rotations import cross, quat_to_rotmat
from ..sensors import Measurement
from ..vehicle import VehicleParams, rotor_wrench

__all__ = [
    "EstimatorGains",
    "EstimatorState",
    "initial_state",
    "estimator_update",
    "WrenchEstimator",
    "ESTIMATORS",
    "make_estimator",
]



#: the smallest gain (1/s): a settling time 2/K of at most 200 s. Below it the estimate would
#: follow no contact, and the windows that span 2/K (release, re-arm) would grow without bound.
MIN_GAIN = 0.01


def _gain3(name: str, v) -> tuple[float, float, float]:
    a = np.broadcast_to(np.asarray(v, dtype=float), (3,))
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ParameterError(f"EstimatorGains.{name}", f"must be finite and > 0, got {v!r}")
    if np.any(a < MIN_GAIN):
        raise ParameterError(f"EstimatorGains.{name}",
                             f"must be at least {MIN_GAIN} 1/s (a settling time 2/K of at most "
                             f"{2.0 / MIN_GAIN:g} s), got {v!r}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class EstimatorGains:
    """Filter gains of the wrench estimators (1/s): 63 % of a step after ``1/K``.

    Parameters
    ----------
    k_f : float or 3 floats
        Force gain per world axis (1/s), at least :data:`MIN_GAIN`. Seed: 2.
    k_m : float or 3 floats
        Torque gain per body axis (1/s), at least :data:`MIN_GAIN`. Seed: 6.
    """

    k_f: float | tuple[float, float, float] = 2.0
    k_m: float | tuple[float, float, float] = 6.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "k_f", _gain3("k_f", self.k_f))
        object.__setattr__(self, "k_m", _gain3("k_m", self.k_m))

    def alphas(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH filter coefficients ``1 - exp(-K dt)`` for force and torque."""
        if not (math.isfinite(dt) and dt > 0):
            raise ParameterError("dt", f"must be finite and > 0, got {dt!r}")
        return -np.expm1(-np.asarray(self.k_f) * dt), -np.expm1(-np.asarray(self.k_m) * dt)


class EstimatorState(NamedTuple):
    """State of an estimator between samples (every array broadcasts over a batch).

    Attributes
    ----------
    f_W : (..., 3) estimated force, world frame (N)
    m_B : (..., 3) estimated torque, body frame (N·m)
    mv_W : (..., 3) previous linear momentum ``m v_W`` (kg·m/s)
    Jw_B : (..., 3) previous angular momentum ``J w_B`` (kg·m²/s)
    kf_W : (..., 3) previous known force ``m g e3 + R f_B (+ model)`` (N)
    km_B : (..., 3) previous known torque ``m_B - w × J w (+ model)`` (N·m)
    started : bool, whether a previous sample exists
    """

    f_W: np.ndarray
    m_B: np.ndarray
    mv_W: np.ndarray
    Jw_B: np.ndarray
    kf_W: np.ndarray
    km_B: np.ndarray
    started: bool


def initial_state(batch_shape: tuple[int, ...] = ()) -> EstimatorState:
    """A zero estimate with no previous sample."""
    z = np.zeros(batch_shape + (3,))
    return EstimatorState(z, z, z, z, z, z, False)


def _known_terms(meas: Measurement, vehicle: VehicleParams, known_wrench):
    R = quat_to_rotmat(meas.q_WB)
    f_B, m_B = rotor_wrench(meas.omega, vehicle)
    w = meas.gyro_B
    Jw = w @ vehicle.J.T
    kf = np.einsum("...ij,...j->...i", R, f_B)
    kf[..., 2] += vehicle.mass * vehicle.g
    km = m_B - cross(w, Jw)
    fa = 0.0
    if known_wrench is not None:
        fa, ma = known_wrench
        kf = kf + fa
        km = km + ma
    return R, f_B, m_B, Jw, kf, km, fa


def estimator_update(
    kind: str,
    state: EstimatorState,
    meas: Measurement,
    dt: float,
    vehicle: VehicleParams,
    gains: EstimatorGains,
    known_wrench: tuple[np.ndarray, np.ndarray] | None = None,
) -> EstimatorState:
    """One estimator step: a pure function of (state, measurement, parameters).

    Parameters
    ----------
    kind : {"momentum", "acceleration", "hybrid"}
    state : EstimatorState
        State after the previous sample.
    meas : Measurement
        The new sample (shapes (..., 3), (..., n), (..., 4)).
    dt : float
        Time since the previous sample (s).
    vehicle : VehicleParams
        The estimator's own vehicle model (mass, inertia, rotor model).
    gains : EstimatorGains
    known_wrench : (f_W (..., 3) N, m_B (..., 3) N·m), optional
        Extra known wrench of this sample (an aerodynamic model's prediction, say): it joins the
        known terms, so the estimate is the unmodelled remainder.

    Returns
    -------
    EstimatorState
        ``.f_W`` (N, world) and ``.m_B`` (N·m, body) are the new estimate.
    """
    if kind not in ESTIMATORS:
        raise ParameterError("estimator", f"unknown estimator {kind!r}; known: {', '.join(ESTIMATORS)}")
    a_f, a_m = gains.alphas(dt)
    R, f_B, m_B, Jw, kf, km, f_model = _known_terms(meas, vehicle, known_wrench)
    m = vehicle.mass
    mv = m * meas.v_W
    f_hat, m_hat = state.f_W, state.m_B

    # force
    if kind == "momentum":
        if state.started:
            u_f = (mv - state.mv_W) / dt - 0.5 * (kf + state.kf_W)
            f_hat = f_hat + a_f * (u_f - f_hat)
    else:
        # the model's force is a known term on this path too
        u_f = np.einsum("...ij,...j->...i", R, m * meas.acc_B - f_B) - f_model
        f_hat = f_hat + a_f * (u_f - f_hat)
    # torque
    if state.started:
        if kind == "acceleration":
            u_m = (Jw - state.Jw_B) / dt - km
        else:
            u_m = (Jw - state.Jw_B) / dt - 0.5 * (km + state.km_B)
        m_hat = m_hat + a_m * (u_m - m_hat)
    return EstimatorState(f_hat, m_hat, mv, Jw, kf, km, True)


class WrenchEstimator:
    """Stateful wrapper around :func:`estimator_update`.

    Parameters
    ----------
    kind : {"momentum", "acceleration", "hybrid"}
    vehicle : VehicleParams
        The estimator's vehicle model (may differ from the plant's).
    gains : EstimatorGains, optional
    """

    def __init__(self, kind: str, vehicle: VehicleParams, gains: EstimatorGains | None = None):
        if kind not in ESTIMATORS:
            raise ParameterError(
                "estimator", f"unknown estimator {kind!r}; known: {', '.join(ESTIMATORS)}"
            )
        self.name = kind
        self.vehicle = vehicle
        self.gains = gains or EstimatorGains()
        self.state = initial_state()

    def reset(self, batch_shape: tuple[int, ...] = ()) -> None:
        """Forget every sample."""
        self.state = initial_state(batch_shape)

    def update(self, meas: Measurement, dt: float,
               known_wrench: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Feed one sample (and its extra known wrench, if any); returns ``(f_hat_W, m_hat_B)`` (N, N·m)."""
        self.state = estimator_update(
            self.name, self.state, meas, dt, self.vehicle, self.gains, known_wrench
        )
        return self.state.f_W, self.state.m_B


def make_estimator(name: str, vehicle: VehicleParams, gains: EstimatorGains | None = None) -> WrenchEstimator:
    """An estimator by name ("momentum", "acceleration" or "hybrid")."""
    return WrenchEstimator(name, vehicle, gains)

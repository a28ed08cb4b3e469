"""Geometric tracking controller with external-wrench compensation (SPEC §3, corrected eq. 7-8).

Position loop (world NED)::

    f_cmd_W = m (a_d - K_v e_v - K_p e_p) - m g e3 - f̂_ext_W
    T       = -f_cmd_W · (R_WB e3)
    b3_d    = -f_cmd_W / ‖f_cmd_W‖

The commanded force keeps at least ``min_lift·m·g`` upward and at most
``max_tilt`` from the vertical (horizontal part scaled down first), so a
large error never asks the vehicle to turn over.

Attitude loop with the geometric error ``e_R = ½ vee(R_dᵀR - RᵀR_d)``::

    m_B = J (-K_R e_R - K_w (w_B - w_d)) + w_B × J w_B - m̂_ext_B

``w_d = 0`` (the reference attitude's own rate is not fed forward). The
controller sees measurements only (state estimate and gyro).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..rotations import cross, quat_to_rotmat
from ..vehicle import VehicleParams, allocate

__all__ = ["ControllerGains", "SEED_GAINS", "controller_step", "TrackingController"]


def _pos3(name, v):
    a = np.broadcast_to(np.asarray(v, dtype=float), (3,))
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ParameterError(f"ControllerGains.{name}", f"must be finite and > 0 (a stable loop), got {v!r}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the tracking controller (validated; every loop must be stable).

    Parameters
    ----------
    kp : 3 floats, 1/s²   position gain per world axis
    kv : 3 floats, 1/s    velocity gain per world axis
    kR : 3 floats, 1/s²   attitude gain per body axis (per unit inertia)
    kw : 3 floats, 1/s    rate gain per body axis (per unit inertia)
    compensate_force : bool   subtract f̂_ext_W in the position loop
    compensate_torque : bool  subtract m̂_ext_B in the attitude loop
    max_tilt : float, rad     largest commanded tilt; vertical force has priority
    min_lift : float          smallest commanded upward force, as a fraction of m·g
    """

    kp: tuple[float, float, float] = (2.0, 2.0, 4.0)
    kv: tuple[float, float, float] = (4.0, 4.0, 8.0)
    kR: tuple[float, float, float] = (100.0, 100.0, 100.0)
    kw: tuple[float, float, float] = (60.0, 60.0, 60.0)
    compensate_force: bool = True
    compensate_torque: bool = True
    max_tilt: float = math.radians(60.0)
    min_lift: float = 0.2

    def __post_init__(self):
        for f in ("kp", "kv", "kR", "kw"):
            object.__setattr__(self, f, _pos3(f, getattr(self, f)))
        if not (0 < self.max_tilt < math.pi / 2):
            raise ParameterError("ControllerGains.max_tilt",
                                 f"must be in (0, π/2) rad, got {self.max_tilt!r}")
        if not (0 < self.min_lift <= 1):
            raise ParameterError("ControllerGains.min_lift", f"must be in (0, 1], got {self.min_lift!r}")

    def check_rate(self, dt: float) -> None:
        """Reject gains whose sampled loops are unstable at control period ``dt`` (s).

        Each axis is a double integrator under PD with zero-order hold; its
        discrete closed loop must have spectral radius < 1.
        """
        if not (math.isfinite(dt) and 1e-4 <= dt <= 0.1):
            raise ParameterError("dt_control", f"must be within [1e-4, 0.1] s, got {dt!r}")
        A = np.array([[1.0, dt], [0.0, 1.0]])
        B = np.array([[0.5 * dt * dt], [dt]])
        for names, ks, kd in (("kp/kv", self.kp, self.kv), ("kR/kw", self.kR, self.kw)):
            for i in range(3):
                K = np.array([[ks[i], kd[i]]])
                rho = max(abs(np.linalg.eigvals(A - B @ K)))
                if rho >= 1.0:
                    raise ParameterError(
                        f"ControllerGains.{names}",
                        f"axis {i}: loop unstable at dt_control={dt} s (spectral radius {rho:.3f})",
                    )


SEED_GAINS = ControllerGains()


def controller_step(
    p_d, v_d, a_d, yaw_d, p_W, v_W, q_WB, w_B, f_hat_W, m_hat_B,
    vehicle: VehicleParams, gains: ControllerGains,
):
    """One control step, a pure function.

    Parameters
    ----------
    p_d, v_d, a_d : (..., 3) reference position (m), velocity (m/s), acceleration (m/s²), NED
    yaw_d : (...) reference yaw (rad)
    p_W, v_W : (..., 3) measured position and velocity, NED
    q_WB : (..., 4) measured attitude (w, x, y, z)
    w_B : (..., 3) measured body rates (rad/s)
    f_hat_W : (..., 3) estimated external force, world (N)
    m_hat_B : (..., 3) estimated external torque, body (N·m)
    vehicle : VehicleParams (the controller's model)
    gains : ControllerGains

    Returns
    -------
    thrust : (...) N
    m_B : (..., 3) N·m
    omega_cmd : (..., n) rad/s after allocation and saturation
    R_d : (..., 3, 3) desired attitude
    """
    m = vehicle.mass
    kp, kv = np.asarray(gains.kp), np.asarray(gains.kv)
    kR, kw = np.asarray(gains.kR), np.asarray(gains.kw)
    f_cmd = m * (a_d - kv * (v_W - v_d) - kp * (p_W - p_d))
    f_cmd[..., 2] -= m * vehicle.g
    if gains.compensate_force:
        f_cmd = f_cmd - f_hat_W
    # keep some lift and bound the tilt, vertical first (no command to flip over)
    lift = np.maximum(-f_cmd[..., 2], gains.min_lift * m * vehicle.g)
    h = np.linalg.norm(f_cmd[..., :2], axis=-1)
    h_max = lift * math.tan(gains.max_tilt)
    scale = np.where(h > h_max, h_max / np.maximum(h, 1e-12), 1.0)
    f_cmd = np.concatenate([f_cmd[..., :2] * scale[..., None], -lift[..., None]], axis=-1)
    R = quat_to_rotmat(q_WB)
    thrust = np.maximum(-np.einsum("...i,...i->...", f_cmd, R[..., :, 2]), 0.0)
    b3 = -f_cmd / np.linalg.norm(f_cmd, axis=-1, keepdims=True)
    c1 = np.stack([np.cos(yaw_d), np.sin(yaw_d), np.zeros(np.shape(yaw_d))], axis=-1)
    b2 = cross(b3, c1)
    b2 = b2 / np.linalg.norm(b2, axis=-1, keepdims=True)
    b1 = cross(b2, b3)
    R_d = np.stack([b1, b2, b3], axis=-1)
    E = np.swapaxes(R_d, -1, -2) @ R
    E = E - np.swapaxes(E, -1, -2)
    e_R = 0.5 * np.stack([E[..., 2, 1], E[..., 0, 2], E[..., 1, 0]], axis=-1)
    Jw = w_B @ vehicle.J.T
    m_B = (-kR * e_R - kw * w_B) @ vehicle.J.T + cross(w_B, Jw)
    if gains.compensate_torque:
        m_B = m_B - m_hat_B
    omega_cmd, _ = allocate(thrust, m_B, vehicle)
    return thrust, m_B, omega_cmd, R_d


class TrackingController:
    """Stateful wrapper of :func:`controller_step` (it holds no state but its parameters).

    One vehicle's step (1-D inputs) runs the compiled transcription of :func:`controller_step`,
    :func:`aerowrench.sim.compiled.controller_kernel`, the controller the compiled closed loop
    flies (tests/sim/test_compiled_loop.py checks the two agree to 1e-12); batched inputs run
    :func:`controller_step` itself.
    """

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains = SEED_GAINS):
        self.vehicle = vehicle
        self.gains = gains
        self._compiled = None

    def __call__(self, ref, meas, f_hat_W, m_hat_B):
        """``ref`` is ``(p_d, v_d, a_d, yaw_d)``; returns ``(thrust, m_B, omega_cmd)``."""
        p_d, v_d, a_d, yaw_d = ref
        if np.ndim(meas.p_W) == 1 and np.ndim(yaw_d) == 0:
            if self._compiled is None:
                from ..sim.compiled import controller_kernel, controller_params

                v = self.vehicle
                self._compiled = (controller_kernel, controller_params(v, self.gains),
                                  np.ascontiguousarray(v.J, dtype=float),
                                  np.ascontiguousarray(v.allocation_pinv, dtype=float))
            kernel, cp, J, Ainv = self._compiled
            m_B, om = np.empty(3), np.empty(self.vehicle.n_rotors)
            a = [np.ascontiguousarray(x, dtype=float) for x in (p_d, v_d, a_d, meas.p_W, meas.v_W, meas.q_WB,
                                                                  meas.gyro_B, f_hat_W, m_hat_B)]
            T = kernel(a[0], a[1], a[2], float(yaw_d), *a[3:], cp, J, Ainv, m_B, om)
            return T, m_B, om
        T, m_B, om, _ = controller_step(p_d, v_d, a_d, yaw_d, meas.p_W, meas.v_W, meas.q_WB,
                                        meas.gyro_B, f_hat_W, m_hat_B, self.vehicle, self.gains)
        return T, m_B, om

"""Rigid-body multirotor dynamics (SPEC §2, eq. 1-3) and the built-in plant.

State ``x`` (13,): ``p_W`` (m, NED), ``v_W`` (m/s), ``q_WB`` (w, x, y, z),
``w_B`` (rad/s, FRD); rotor speeds ``omega`` (n,) rad/s are kept beside it.

:func:`state_derivative` is the pure, python-control style ``f(t, x, u, params)``
(numpy, broadcasting over a leading batch axis). :func:`integrate` is the same
model in a compiled (numba) kernel (:func:`aerowrench.kernels.rk4_integrate`, the
plant's one RK4 driver, with or without the aerodynamics below; every compiled
kernel lives in :mod:`aerowrench.kernels`) that advances a batch of vehicles by a
number of fixed RK4 physics steps with the rotor command held: the motor's
first-order lag is linear with a constant command, so rotor speeds are
evaluated in closed form inside each step, ``ϖ(s) = c + (ϖ₀ - c)·exp(-s/τ)``
(τ_up when speeding up, τ_down when slowing, τ = 0 an ideal motor).
The two are cross-checked in tests/plant/test_dynamics.py.

External wrench inputs, sampled at the start of each physics step and held
over it (zero-order hold):

- ``F_W`` (N, S, D, 3): world-frame forces at body points ``P_B`` (D, 3);
- ``F_B`` (N, S, D, 3): body-fixed forces at the same points;
- ``M_B`` (N, S, 3): pure body torques.

so that ``f_ext_W = Σ (F_W + R F_B)`` and
``m_ext_B = Σ P_B × (Rᵀ F_W + F_B) + M_B``.

Aerodynamics (SPEC §5; optional, :class:`aerowrench.aero.params.AeroParams`)
------------------------------------------------------------------------------
With a wind sample ``w_W`` per physics step (held over it), airspeed
``v_r_W = v_W - w_W``; rotors mounted flat (``R_BP = I``). Per rotor ``i`` at hub
``r_i`` spinning at ``ϖ_i``, evaluated once per physics step, at its midpoint (the state
predicted with the previous step's aerodynamic wrench), and held over the four RK4 stages like
the applied forces (second order in the step; :func:`aerowrench.kernels.rk4_integrate`):

- hub airspeed ``v_hub_i = R_WBᵀ v_r_W + w_B × r_i`` (body), axial speed
  ``V_c = -v_hub_z`` (positive in climb), in-plane speed ``V_xy = ‖v_hub_xy‖``;
- thrust and induced velocity solved together (blade element + momentum theory, as
  :func:`aerowrench.aero.rotor.thrust_with_inflow`):
  ``T = max(0, k_f ϖ² - k_inflow ϖ (V_c + v_i - v_h0))``,
  ``v_i·sqrt(V_xy² + (V_c + v_i)²) = T/(2ρA)``, ``v_h0 = ϖ sqrt(k_f/(2ρA))``.
  Eliminating ``T`` leaves one equation in ``v_i``, solved by Newton's method
  warm-started from the previous step's solution (the plant keeps it between steps),
  at most :data:`MAX_ITER_STEP` steps, stopping at a residual of 1e-13 relative or a Newton
  step below 1e-5 ``v_h0`` (then within about 1e-10, quadratic convergence), safeguarded
  by bisection in a bracket that keeps ``V_c + v_i >= 0`` (unique root there). This is the
  normal working state, continued smoothly into the vortex-ring state; it is not the numpy
  solver's branch logic for steep descent (``V_c < -1.7 v_h``: windmill brake), which the
  plant does not model;
- rotor drag ``f_i = -ϖ_i diag(d) v_hub_i`` at the hub (so it makes a torque);
- the thrust change ``ΔT_i = T_i - k_f ϖ²`` along ``-z_B`` at the hub;
- optionally the reaction-torque change ``ΔQ_i = s_i (P_a,i - k_f ϖ² v_h0)/ϖ_i`` about
  ``z_B`` (``P_a = T (v_i + V_c)``: the induced + climb power leaves the shaft torque);

plus body drag ``-½ ρ C_D A ‖v_r‖ v_r`` at the centre of mass. The aerodynamic
wrench is everything the air does beyond the nominal rotor model ``T = k_f ϖ²``,
``Q = k_m ϖ²``: ``f_aero_W`` (world, at the CoM) and ``m_aero_B`` (body, about the
CoM), the part of the external wrench an estimator using the nominal rotor model
sees. Rotor power: ideal ``P_a,i = T_i (v_i + V_c,i)``, electrical from the
motor model. :func:`aero_truth` evaluates all of it (numpy in and out).
"""

from __future__ import annotations

import math

import numpy as np

from .._memo import IdentityMemo
from ..kernels import plant_aero_truth_batch, rk4_integrate
from ..rotations import cross, quat_to_rotmat
from ..vehicle import VehicleParams, rotor_wrench

__all__ = ["state_derivative", "external_wrench", "integrate", "RigidBodyPlant", "hover_state",
           "aero_truth", "MAX_ITER_STEP", "MAX_ITER_OBSERVE"]


def external_wrench(q_WB, F_W, F_B, P_B, M_B):
    """External wrench from point forces and torques (numpy, broadcasting).

    Parameters
    ----------
    q_WB : (..., 4)
    F_W, F_B : (..., D, 3) world- and body-frame forces (N) at points ``P_B`` (D, 3) (m)
    M_B : (..., 3) pure torque (N·m)

    Returns
    -------
    f_ext_W : (..., 3) N, m_ext_B : (..., 3) N·m
    """
    R = quat_to_rotmat(q_WB)
    F_in_B = np.einsum("...ji,...dj->...di", R, F_W) + F_B
    f_W = F_W.sum(-2) + np.einsum("...ij,...j->...i", R, F_B.sum(-2))
    m_B = cross(P_B, F_in_B).sum(-2) + M_B
    return f_W, m_B


def state_derivative(t, x, u, params: VehicleParams, f_ext_W=None, m_ext_B=None):
    """Time derivative of the rigid-body state (eq. 1-3).

    Parameters
    ----------
    t : float
        Time (s), unused (the model is time-invariant).
    x : (..., 13) state ``(p_W, v_W, q_WB, w_B)``.
    u : (..., n) rotor speeds (rad/s), taken as the actual speeds.
    params : VehicleParams
    f_ext_W : (..., 3), optional, external force in the world frame (N)
    m_ext_B : (..., 3), optional, external torque about the CoM, body frame (N·m)

    Returns
    -------
    (..., 13)
    """
    x = np.asarray(x, dtype=float)
    v, q, w = x[..., 3:6], x[..., 6:10], x[..., 10:13]
    f_B, m_B = rotor_wrench(np.asarray(u, dtype=float), params)
    R = quat_to_rotmat(q)
    acc = np.einsum("...ij,...j->...i", R, f_B) / params.mass
    acc[..., 2] += params.g
    if f_ext_W is not None:
        acc = acc + np.asarray(f_ext_W) / params.mass
    tau = m_B - cross(w, w @ params.J.T)
    if m_ext_B is not None:
        tau = tau + np.asarray(m_ext_B)
    dw = tau @ params.J_inv.T
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    dq = 0.5 * np.stack(
        [
            -qx * wx - qy * wy - qz * wz,
            qw * wx + qy * wz - qz * wy,
            qw * wy - qx * wz + qz * wx,
            qw * wz + qx * wy - qy * wx,
        ],
        axis=-1,
    )
    return np.concatenate([v, acc, dq, dw], axis=-1)


#: Newton steps allowed per physics step (warm-started; one or two are used in steady flight).
MAX_ITER_STEP = 6
#: ... and when reporting the truth (the same warm start, to full precision; bisection steps
#: included, 60 halvings reach 1e-18 of the bracket).
MAX_ITER_OBSERVE = 60


#: the kernels' aerodynamic arguments per (vehicle, aero) pair, and the vehicles' inertias as the
#: kernels take them (writable: a frozen parameter's read-only array is an argument type of its own,
#: another compiled build)
_AERO_ARGS = IdentityMemo()
_INERTIAS = IdentityMemo()
#: :func:`_aero_args` of no aerodynamics (the kernel does not read them)
_NO_AERO = (np.zeros(3), 0.0, 0.0, 0.0, 0.0, False)


def _aero_args(params: VehicleParams, aero):
    """The aerodynamic arguments of the compiled kernels, in order (made once per (vehicle, aero) pair)."""
    return _AERO_ARGS.get((params, aero), lambda: (
        np.asarray(aero.rotor_drag, dtype=float), aero.cd_area, aero.rho,
        1.0 / (2.0 * aero.rho * params.rotor_area), aero.k_inflow, aero.inflow_torque))


def integrate(x, omega, omega_cmd, dt, params: VehicleParams, F_W, F_B, P_B, M_B,
              record: bool = False, *, aero=None, wind_W=None, v_induced=None):
    """Advance a batch of vehicles by ``S`` RK4 physics steps, in place.

    Parameters
    ----------
    x : (N, 13) float64, C-contiguous; updated in place.
    omega : (N, n) actual rotor speeds (rad/s); updated in place.
    omega_cmd : (N, n) rotor speed commands (rad/s), held over the S steps.
    dt : float, physics step (s).
    params : VehicleParams
    F_W, F_B : (N, S, D, 3) forces (N), P_B : (D, 3) points (m), M_B : (N, S, 3) torques (N·m)
    record : bool
        Return the state after every physics step.
    aero : AeroParams, optional
        Aerodynamics (module doc, "Aerodynamics"); None: none (the kernel of SPEC §2 only).
    wind_W : (N, S, 3), optional
        Wind velocity (m/s, world NED) per physics step, held over it; default still air.
    v_induced : (N, n), optional, with ``aero``
        Induced velocity per rotor (m/s): the Newton warm start, updated in place (default:
        the hover values of ``omega``, not kept).

    Returns
    -------
    (traj_x (N, S, 13), traj_omega (N, S, n)) if ``record`` else None
    """
    N, S = F_W.shape[0], F_W.shape[1]
    if record:
        tx = np.empty((N, S, 13))
        to = np.empty((N, S, omega.shape[1]))
    else:
        tx = np.empty((N, 0, 13))
        to = np.empty((N, 0, omega.shape[1]))
    cmd = np.ascontiguousarray(np.clip(omega_cmd, params.omega_min, params.omega_max), dtype=float)
    if aero is None:
        # (v_induced unused; an array as the compiled loop passes it, so that both share one compiled kernel)
        wind, aero_args, v_induced = None, _NO_AERO, np.zeros_like(omega)
    else:
        wind = np.zeros((N, S, 3)) if wind_W is None else np.ascontiguousarray(wind_W, dtype=float)
        aero_args = _aero_args(params, aero)
        if v_induced is None:  # a fresh warm start at the hover values (not kept)
            v_induced = np.abs(omega) * math.sqrt(params.k_f / (2.0 * aero.rho * params.rotor_area))
    J, J_inv = _INERTIAS.get((params,), lambda: (np.array(params.J, dtype=float),
                                                  np.array(params.J_inv, dtype=float)))
    rk4_integrate(x, omega, cmd, float(dt), params.mass, params.g, J, J_inv, params.k_f,
                  params.k_m, params.r_B, params.spin, params.tau_motor_up, params.tau_motor_down,
                  F_W, F_B, P_B, M_B, wind, *aero_args, v_induced, MAX_ITER_STEP, tx, to)
    return (tx, to) if record else None


def aero_truth(params: VehicleParams, aero, x, omega, wind_W=None, v_induced0=None) -> dict:
    """The plant's aerodynamics along samples (module doc, "Aerodynamics"), numpy in and out.

    Parameters
    ----------
    params : VehicleParams
    aero : AeroParams
    x : (K, 13) states; omega : (K, n) rotor speeds (rad/s)
    wind_W : (K, 3) wind (m/s, world NED), default still air
    v_induced0 : (n,) Newton warm start of the first sample (default: hover values of
        ``omega[0]``); each sample starts from the previous one's solution.

    Returns
    -------
    dict of arrays: ``f_aero_W`` (K, 3) N, ``m_aero_B`` (K, 3) N·m, ``thrust`` (K, n) N,
    ``v_induced`` (K, n) m/s, ``V_c`` (K, n) m/s (axial speed, positive in climb),
    ``aero_power`` (K, n) W (``T (v_i + V_c)``), ``power`` (K, n) W (electrical, motor model).
    """
    X = np.ascontiguousarray(x, dtype=float)
    OM = np.ascontiguousarray(omega, dtype=float)
    K, n = OM.shape
    W = np.zeros((K, 3)) if wind_W is None else np.ascontiguousarray(wind_W, dtype=float)
    if v_induced0 is None:
        v_induced0 = np.abs(OM[0]) * math.sqrt(params.k_f / (2.0 * aero.rho * params.rotor_area))
    T, v, Vc, out = np.empty((K, n)), np.empty((K, n)), np.empty((K, n)), np.empty((K, 6))
    plant_aero_truth_batch(X, OM, W, params.r_B, params.spin, params.k_f, *_aero_args(params, aero),
                           np.ascontiguousarray(v_induced0, dtype=float), MAX_ITER_OBSERVE, T, v, Vc, out)
    return _truth(T, v, Vc, out, aero.motor)


def _truth(T, v, Vc, out, motor) -> dict:
    """The truth dict of :func:`aero_truth` from the kernel's outputs (``out`` (..., 6)), with the powers."""
    Pa = T * (v + Vc)
    return {"f_aero_W": out[..., :3], "m_aero_B": out[..., 3:], "thrust": T, "v_induced": v, "V_c": Vc,
            "aero_power": Pa, "power": motor.electrical_power(Pa)}


def hover_state(params: VehicleParams, p_W=(0.0, 0.0, 0.0), yaw: float = 0.0):
    """Hover equilibrium: state (13,) at rest and rotor speeds (n,) with thrust ``m·g``."""
    x = np.zeros(13)
    x[0:3] = p_W
    x[6] = math.cos(yaw / 2)
    x[9] = math.sin(yaw / 2)
    from ..vehicle import allocate

    om, _ = allocate(np.asarray(params.hover_thrust), np.zeros(3), params)
    return x, om


class RigidBodyPlant:
    """The built-in plant: rigid body + rotors, fixed-step RK4 (the :class:`Plant` interface).

    Parameters
    ----------
    params : VehicleParams
        The true vehicle.
    dt : float
        Physics step (s), 1e-5 ≤ dt ≤ 0.01; default 1 ms.
    aero : AeroParams, optional
        The plant's aerodynamics (SPEC §5, module doc): rotor drag at the
        hubs, body drag, per-rotor momentum theory with the thrust and torque change with
        inflow, and rotor power. None (default): the rigid body of SPEC §2 only, exactly as
        without this argument; wind is then refused.

    Notes
    -----
    With ``aero``, the plant keeps each rotor's induced velocity between steps
    (:attr:`v_induced`, m/s) as the warm start of its Newton solve, and
    :meth:`observe` reports the aerodynamic wrench, the wind and the rotor powers.
    """

    name = "builtin"

    def __init__(self, params: VehicleParams, dt: float = 1e-3, aero=None):
        from ..aero.params import AeroParams
        from ..errors import ParameterError

        if not (math.isfinite(dt) and 1e-5 <= dt <= 0.01):
            raise ParameterError("dt_physics", f"must be within [1e-5, 0.01] s, got {dt!r}")
        if aero is not None and not isinstance(aero, AeroParams):
            raise ParameterError("aero", f"must be an AeroParams or None, got {type(aero).__name__}")
        self.params = params
        self.dt = float(dt)
        self.aero = aero
        self.x = np.zeros((1, 13))
        self.omega = np.zeros((1, params.n_rotors))
        self.v_induced = np.zeros((1, params.n_rotors))
        n = params.n_rotors
        self._buf = (np.zeros((1, 3)), np.empty((1, n)), np.empty((1, n)), np.empty((1, n)), np.empty((1, 6)))

    def reset(self, x0: np.ndarray, omega0: np.ndarray) -> None:
        """Set the state (13,) and rotor speeds (n,); induced velocities start at their hover values."""
        self.x = np.ascontiguousarray(np.asarray(x0, dtype=float).reshape(1, 13)).copy()
        self.omega = np.ascontiguousarray(np.asarray(omega0, dtype=float).reshape(1, -1)).copy()
        if self.aero is not None:
            k = math.sqrt(self.params.k_f / (2.0 * self.aero.rho * self.params.rotor_area))
            self.v_induced = np.abs(self.omega) * k

    @property
    def state(self) -> np.ndarray:
        """Current state (13,)."""
        return self.x[0]

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Current rotor speeds (n,) rad/s."""
        return self.omega[0]

    def _check_wind(self, wind_W):
        if wind_W is not None and self.aero is None:
            from ..errors import ParameterError

            raise ParameterError("wind", "the plant has no aerodynamics: use RigidBodyPlant(..., aero=...)")

    def aero_truth(self, x, omega, wind_W=None):
        """Aerodynamic truth at state ``x`` (13,), rotor speeds ``omega`` (n,), wind ``wind_W`` (3,).

        See :func:`aero_truth` (one sample, solved from the plant's current induced
        velocities, which are not changed).
        """
        W, T, v, Vc, out = self._buf
        W[0] = 0.0 if wind_W is None else wind_W
        p, a = self.params, self.aero
        plant_aero_truth_batch(np.ascontiguousarray(x, dtype=float).reshape(1, 13),
                               np.ascontiguousarray(omega, dtype=float).reshape(1, p.n_rotors), W, p.r_B,
                               p.spin, p.k_f, *_aero_args(p, a), self.v_induced[0], MAX_ITER_OBSERVE, T, v,
                               Vc, out)
        return _truth(T[0].copy(), v[0].copy(), Vc[0].copy(), out[0].copy(), a.motor)

    def observe(self, F_W, F_B, P_B, M_B, contact_mask, M_contact_B, wind_W=None):
        """Truth now (see :class:`aerowrench.plant.PlantTruth`); ``wind_W`` (3,) m/s, NED, or None."""
        from .base import PlantTruth

        self._check_wind(wind_W)
        x = self.x[0].copy()
        om = self.omega[0].copy()
        q = x[6:10]
        f_W, m_B = external_wrench(q, F_W, F_B, P_B, M_B)
        if contact_mask.any():
            c = contact_mask[:, None]
            fc_W, mc_B = external_wrench(q, np.where(c, F_W, 0.0), np.where(c, F_B, 0.0), P_B,
                                         M_contact_B)
        else:
            fc_W, mc_B = np.zeros(3), np.asarray(M_contact_B, dtype=float).copy()
        f_rot_B, _ = rotor_wrench(om, self.params)
        R = quat_to_rotmat(q)
        if self.aero is None:
            acc_B = (f_rot_B + R.T @ f_W) / self.params.mass
            return PlantTruth(x, om, acc_B, f_W, m_B, fc_W, mc_B)
        a = self.aero_truth(x, om, wind_W)
        f_W = f_W + a["f_aero_W"]
        m_B = m_B + a["m_aero_B"]
        acc_B = (f_rot_B + R.T @ f_W) / self.params.mass
        wind = np.zeros(3) if wind_W is None else np.array(wind_W, dtype=float)
        return PlantTruth(x, om, acc_B, f_W, m_B, fc_W, mc_B, f_aero_W=a["f_aero_W"], m_aero_B=a["m_aero_B"],
                          wind_W=wind, thrust=a["thrust"], v_induced=a["v_induced"],
                          aero_power=a["aero_power"], power=a["power"])

    def step(self, omega_cmd, F_W, F_B, P_B, M_B, record: bool = False, wind_W=None):
        """Advance by ``S`` physics steps with the held command.

        Shapes as :func:`integrate` without the batch axis: ``F_W`` (S, D, 3) …,
        ``wind_W`` (S, 3) m/s (world NED, held over each physics step) or None (still air).
        """
        self._check_wind(wind_W)
        kw = {}
        if self.aero is not None:
            kw = {"aero": self.aero, "v_induced": self.v_induced,
                  "wind_W": None if wind_W is None else np.asarray(wind_W, dtype=float)[None]}
        out = integrate(self.x, self.omega, np.asarray(omega_cmd, dtype=float).reshape(1, -1),
                        self.dt, self.params, F_W[None], F_B[None], P_B, M_B[None], record, **kw)
        if record:
            return out[0][0], out[1][0]
        return None

"""Rigid-body multirotor dynamics (SPEC §2, eq. 1-3) and the built-in plant.

State ``x`` (13,): ``p_W`` (m, NED), ``v_W`` (m/s), ``q_WB`` (w, x, y, z),
``w_B`` (rad/s, FRD); rotor speeds ``omega`` (n,) rad/s are kept beside it.

:func:`state_derivative` is the pure, python-control style ``f(t, x, u, params)``
(numpy, broadcasting over a leading batch axis). :func:`integrate` is the same
model in a compiled (numba) kernel that advances a batch of vehicles by a
number of fixed RK4 physics steps with the rotor command held: the motor's
first-order lag is linear with a constant command, so rotor speeds are
evaluated in closed form inside each step, ``ϖ(s) = c + (ϖ₀ - c)·exp(-s/τ)``
(τ_up when speeding up, τ_down when slowing, τ = 0 an ideal motor).
The two are cross-checked in tests/test_dynamics.py.

External wrench inputs, sampled at the start of each physics step and held
over it (zero-order hold):

- ``F_W`` (N, S, D, 3): world-frame forces at body points ``P_B`` (D, 3);
- ``F_B`` (N, S, D, 3): body-fixed forces at the same points;
- ``M_B`` (N, S, 3): pure body torques.

so that ``f_ext_W = Σ (F_W + R F_B)`` and
``m_ext_B = Σ P_B × (Rᵀ F_W + F_B) + M_B``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .rotations import cross, quat_to_rotmat
from .vehicle import VehicleParams, rotor_wrench

__all__ = ["state_derivative", "external_wrench", "integrate", "RigidBodyPlant", "hover_state"]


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


@nb.njit(cache=True, fastmath=False)
def _deriv(x, om, mass, g, J, Jinv, kf, km, rpos, spin, Fw, Fb, Pb, Mb, out):
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    T = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(om.shape[0]):
        w2 = om[i] * om[i]
        Ti = kf * w2
        T += Ti
        mx += -rpos[i, 1] * Ti
        my += rpos[i, 0] * Ti
        mz += spin[i] * km * w2
    # external wrench
    fx = 0.0
    fy = 0.0
    fz = 0.0
    for d in range(Pb.shape[0]):
        a0, a1, a2 = Fw[d, 0], Fw[d, 1], Fw[d, 2]
        b0, b1, b2 = Fb[d, 0], Fb[d, 1], Fb[d, 2]
        fx += a0 + r00 * b0 + r01 * b1 + r02 * b2
        fy += a1 + r10 * b0 + r11 * b1 + r12 * b2
        fz += a2 + r20 * b0 + r21 * b1 + r22 * b2
        c0 = r00 * a0 + r10 * a1 + r20 * a2 + b0
        c1 = r01 * a0 + r11 * a1 + r21 * a2 + b1
        c2 = r02 * a0 + r12 * a1 + r22 * a2 + b2
        p0, p1, p2 = Pb[d, 0], Pb[d, 1], Pb[d, 2]
        mx += p1 * c2 - p2 * c1
        my += p2 * c0 - p0 * c2
        mz += p0 * c1 - p1 * c0
    mx += Mb[0]
    my += Mb[1]
    mz += Mb[2]
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = (-r02 * T + fx) / mass
    out[4] = (-r12 * T + fy) / mass
    out[5] = (-r22 * T + fz) / mass + g
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    hx = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    hy = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    hz = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    tx = mx - (wy * hz - wz * hy)
    ty = my - (wz * hx - wx * hz)
    tz = mz - (wx * hy - wy * hx)
    out[10] = Jinv[0, 0] * tx + Jinv[0, 1] * ty + Jinv[0, 2] * tz
    out[11] = Jinv[1, 0] * tx + Jinv[1, 1] * ty + Jinv[1, 2] * tz
    out[12] = Jinv[2, 0] * tx + Jinv[2, 1] * ty + Jinv[2, 2] * tz


@nb.njit(cache=True)
def _motor(om0, cmd, s, tau_up, tau_dn, out):
    for i in range(om0.shape[0]):
        tau = tau_up if cmd[i] > om0[i] else tau_dn
        if tau <= 0.0:
            out[i] = cmd[i]
        else:
            out[i] = cmd[i] + (om0[i] - cmd[i]) * math.exp(-s / tau)


@nb.njit(cache=True)
def _integrate(x, om, cmd, dt, mass, g, J, Jinv, kf, km, rpos, spin, tau_up, tau_dn,
               Fw, Fb, Pb, Mb, traj_x, traj_om):
    N = x.shape[0]
    S = Fw.shape[1]
    n = om.shape[1]
    k1 = np.empty(13)
    k2 = np.empty(13)
    k3 = np.empty(13)
    k4 = np.empty(13)
    xt = np.empty(13)
    omh = np.empty(n)
    om1 = np.empty(n)
    for b in range(N):
        for s in range(S):
            xb = x[b]
            ob = om[b]
            _motor(ob, cmd[b], 0.5 * dt, tau_up, tau_dn, omh)
            _motor(ob, cmd[b], dt, tau_up, tau_dn, om1)
            _deriv(xb, ob, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s], k1)
            for i in range(13):
                xt[i] = xb[i] + 0.5 * dt * k1[i]
            _deriv(xt, omh, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s], k2)
            for i in range(13):
                xt[i] = xb[i] + 0.5 * dt * k2[i]
            _deriv(xt, omh, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s], k3)
            for i in range(13):
                xt[i] = xb[i] + dt * k3[i]
            _deriv(xt, om1, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s], k4)
            for i in range(13):
                xb[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            nq = math.sqrt(xb[6] ** 2 + xb[7] ** 2 + xb[8] ** 2 + xb[9] ** 2)
            for i in range(6, 10):
                xb[i] /= nq
            for i in range(n):
                ob[i] = om1[i]
            if traj_x.shape[1] > 0:
                for i in range(13):
                    traj_x[b, s, i] = xb[i]
                for i in range(n):
                    traj_om[b, s, i] = ob[i]


def integrate(x, omega, omega_cmd, dt, params: VehicleParams, F_W, F_B, P_B, M_B,
              record: bool = False):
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
    cmd = np.clip(omega_cmd, params.omega_min, params.omega_max)
    _integrate(x, omega, np.ascontiguousarray(cmd, dtype=float), float(dt), params.mass, params.g,
               params.J, params.J_inv, params.k_f, params.k_m, params.r_B, params.spin,
               params.tau_motor_up, params.tau_motor_down, F_W, F_B, P_B, M_B, tx, to)
    return (tx, to) if record else None


def hover_state(params: VehicleParams, p_W=(0.0, 0.0, 0.0), yaw: float = 0.0):
    """Hover equilibrium: state (13,) at rest and rotor speeds (n,) with thrust ``m·g``."""
    x = np.zeros(13)
    x[0:3] = p_W
    x[6] = math.cos(yaw / 2)
    x[9] = math.sin(yaw / 2)
    from .vehicle import allocate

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
    """

    name = "builtin"

    def __init__(self, params: VehicleParams, dt: float = 1e-3):
        from .errors import ParameterError

        if not (math.isfinite(dt) and 1e-5 <= dt <= 0.01):
            raise ParameterError("dt_physics", f"must be within [1e-5, 0.01] s, got {dt!r}")
        self.params = params
        self.dt = float(dt)
        self.x = np.zeros((1, 13))
        self.omega = np.zeros((1, params.n_rotors))

    def reset(self, x0: np.ndarray, omega0: np.ndarray) -> None:
        """Set the state (13,) and rotor speeds (n,)."""
        self.x = np.ascontiguousarray(np.asarray(x0, dtype=float).reshape(1, 13)).copy()
        self.omega = np.ascontiguousarray(np.asarray(omega0, dtype=float).reshape(1, -1)).copy()

    @property
    def state(self) -> np.ndarray:
        """Current state (13,)."""
        return self.x[0]

    @property
    def rotor_speeds(self) -> np.ndarray:
        """Current rotor speeds (n,) rad/s."""
        return self.omega[0]

    def observe(self, F_W, F_B, P_B, M_B, contact_mask, M_contact_B):
        """Truth now (see :class:`aerowrench.plant.PlantTruth`)."""
        from .plant import PlantTruth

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
        acc_B = (f_rot_B + R.T @ f_W) / self.params.mass
        return PlantTruth(x, om, acc_B, f_W, m_B, fc_W, mc_B)

    def step(self, omega_cmd, F_W, F_B, P_B, M_B, record: bool = False):
        """Advance by ``S`` physics steps with the held command.

        Shapes as :func:`integrate` without the batch axis: ``F_W`` (S, D, 3) …
        """
        out = integrate(self.x, self.omega, np.asarray(omega_cmd, dtype=float).reshape(1, -1),
                        self.dt, self.params, F_W[None], F_B[None], P_B, M_B[None], record)
        if record:
            return out[0][0], out[1][0]
        return None

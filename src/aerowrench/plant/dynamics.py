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
``r_i`` spinning at ``ϖ_i``, evaluated at every RK4 stage:

- hub airspeed ``v_hub_i = R_WBᵀ v_r_W + w_B × r_i`` (body), axial speed
  ``V_c = -v_hub_z`` (positive in climb), in-plane speed ``V_xy = ‖v_hub_xy‖``;
- thrust and induced velocity solved together (blade element + momentum theory, as
  :func:`aerowrench.aero.rotor.thrust_with_inflow`):
  ``T = max(0, k_f ϖ² - k_inflow ϖ (V_c + v_i - v_h0))``,
  ``v_i·sqrt(V_xy² + (V_c + v_i)²) = T/(2ρA)``, ``v_h0 = ϖ sqrt(k_f/(2ρA))``.
  Eliminating ``T`` leaves one equation in ``v_i``, solved by Newton's method
  warm-started from the previous stage's solution (the plant keeps it between steps),
  at most :data:`MAX_ITER_STEP` steps, stopping at a residual of 1e-13 relative, safeguarded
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

import numba as nb
import numpy as np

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
def _rk4_finish(xb, ob, om1, k1, k2, k3, k4, dt, traj_x, traj_om, b, s):
    """Combine the RK4 stages, renormalise the quaternion, take the step's rotor speeds, record."""
    for i in range(13):
        xb[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    nq = math.sqrt(xb[6] ** 2 + xb[7] ** 2 + xb[8] ** 2 + xb[9] ** 2)
    for i in range(6, 10):
        xb[i] /= nq
    for i in range(ob.shape[0]):
        ob[i] = om1[i]
    if traj_x.shape[1] > 0:
        for i in range(13):
            traj_x[b, s, i] = xb[i]
        for i in range(ob.shape[0]):
            traj_om[b, s, i] = ob[i]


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
            _rk4_finish(xb, ob, om1, k1, k2, k3, k4, dt, traj_x, traj_om, b, s)


# --------------------------------------------------------------------------- aerodynamics
# Kept in this file with the kernels that call them: numba's cache is invalidated per source file.

#: Newton steps allowed per RK4 stage (warm-started; one or two are used in steady flight).
MAX_ITER_STEP = 6
#: ... and when reporting the truth (the same warm start, to full precision; bisection steps
#: included, 60 halvings reach 1e-18 of the bracket).
MAX_ITER_OBSERVE = 60


@nb.njit(cache=True, inline="always")
def _inflow_residual(v, V_c, V_xy, c0, a, inv_2rhoA):
    """``g(v) = v·sqrt(V_xy² + (V_c + v)²) - max(T(v), 0)/(2ρA)``, ``T(v) = c0 - a v``, and ``dg/dv``."""
    u = V_c + v
    S = math.sqrt(V_xy * V_xy + u * u)
    T = c0 - a * v
    dg = S + (v * u / S if S > 0.0 else 0.0)
    if T > 0.0:
        return v * S - T * inv_2rhoA, dg + a * inv_2rhoA
    return v * S, dg


@nb.njit(cache=True, inline="always")
def _rotor_inflow(om, V_c, V_xy, v0, k_f, k_inflow, inv_2rhoA, max_iter):
    """Thrust (N) and induced velocity (m/s) of one rotor at speed ``om`` (rad/s); see module doc.

    ``v0`` is the starting induced velocity (a previous solution; <= 0: the hover value).
    Newton's method on ``g(v)`` (:func:`_inflow_residual`), safeguarded by bisection in a
    bracket, stopping when ``|g| <= 1e-13 v_h0²`` (about 1e-13 relative in ``v``) or after
    ``max_iter`` steps. The bracket keeps the flow through the disc downward, ``V_c + v >= 0``
    (there ``g`` is increasing and convex, so the root is unique and Newton converges from any
    start): the normal working state, continued smoothly into the vortex-ring state. Only where
    that has no root (fast descent with edgewise speed) the bracket is ``[0, -V_c]``.
    """
    w = abs(om)
    T0 = k_f * w * w
    vh2 = T0 * inv_2rhoA  # v_h0²
    a = k_inflow * w
    c0 = T0 + a * math.sqrt(vh2) - a * V_c  # T(v) = c0 - a v
    tol = 1e-13 * vh2 + 1e-300
    lo = -V_c if V_c < 0.0 else 0.0
    hi = math.sqrt(max(c0, 0.0) * inv_2rhoA) + lo  # g(hi) >= 0
    if lo > 0.0 and _inflow_residual(lo, V_c, V_xy, c0, a, inv_2rhoA)[0] > 0.0:
        hi = lo
        lo = 0.0
    v = v0 if v0 > 0.0 else math.sqrt(vh2)
    if v < lo:
        v = lo
    elif v > hi:
        v = hi
    for _ in range(max_iter):
        g, dg = _inflow_residual(v, V_c, V_xy, c0, a, inv_2rhoA)
        if abs(g) <= tol:
            break
        if g < 0.0:
            lo = v
        else:
            hi = v
        vn = v - g / dg if dg > 0.0 else -1.0
        if not (lo < vn < hi):
            vn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * (1.0 + hi):
            v = vn
            break
        v = vn
    T = c0 - a * v
    if T < 0.0:
        T = 0.0
    return T, v


@nb.njit(cache=True, inline="always")
def _aero_wrench(x, om, wind, rpos, spin, k_f, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque,
                vi, max_iter, T_out, Vc_out, out):
    """Aerodynamic wrench of one vehicle at state ``x`` (13,), rotor speeds ``om`` (n,), wind ``wind`` (3,).

    ``vi`` (n,) holds the starting induced velocities and is overwritten with the solution;
    ``T_out``/``Vc_out`` (n,) receive each rotor's thrust and axial speed; ``out`` (6,)
    receives ``(f_aero_W, m_aero_B)``.
    """
    sqk = math.sqrt(k_f * inv_2rhoA)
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
    vrx = x[3] - wind[0]
    vry = x[4] - wind[1]
    vrz = x[5] - wind[2]
    # airspeed in the body frame
    bx = r00 * vrx + r10 * vry + r20 * vrz
    by = r01 * vrx + r11 * vry + r21 * vrz
    bz = r02 * vrx + r12 * vry + r22 * vrz
    fx = 0.0
    fy = 0.0
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(om.shape[0]):
        px, py, pz = rpos[i, 0], rpos[i, 1], rpos[i, 2]
        hx = bx + wy * pz - wz * py
        hy = by + wz * px - wx * pz
        hz = bz + wx * py - wy * px
        w = abs(om[i])
        V_c = -hz
        V_xy = math.sqrt(hx * hx + hy * hy)
        T, v = _rotor_inflow(w, V_c, V_xy, vi[i], k_f, k_inflow, inv_2rhoA, max_iter)
        vi[i] = v
        T_out[i] = T
        Vc_out[i] = V_c
        dT = T - k_f * w * w
        gx = -w * drag[0] * hx
        gy = -w * drag[1] * hy
        gz = -w * drag[2] * hz - dT
        fx += gx
        fy += gy
        fz += gz
        mx += py * gz - pz * gy
        my += pz * gx - px * gz
        mz += px * gy - py * gx
        if inflow_torque and w > 1e-9:
            # (P_a - P_h0) / w with P_h0 = k_f w² v_h0 = k_f w³ sqrt(k_f/(2ρA))
            mz += spin[i] * (T * (v + V_c) / w - k_f * w * w * sqk)
    # body force to world, plus body drag (world, at the CoM)
    sp = math.sqrt(vrx * vrx + vry * vry + vrz * vrz)
    c = -0.5 * rho * cd_area * sp
    out[0] = r00 * fx + r01 * fy + r02 * fz + c * vrx
    out[1] = r10 * fx + r11 * fy + r12 * fz + c * vry
    out[2] = r20 * fx + r21 * fy + r22 * fz + c * vrz
    out[3] = mx
    out[4] = my
    out[5] = mz


@nb.njit(cache=True)
def _aero_truth_batch(X, OM, W, rpos, spin, k_f, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque,
                     vi0, max_iter, T_out, v_out, Vc_out, out):
    """:func:`_aero_wrench` along a trajectory ``X`` (K, 13), ``OM`` (K, n), ``W`` (K, 3), warm-started
    sample to sample from ``vi0`` (n,); fills ``T_out``, ``v_out``, ``Vc_out`` (K, n) and ``out`` (K, 6)."""
    n = OM.shape[1]
    vi = vi0.copy()
    Tk = np.empty(n)
    Vk = np.empty(n)
    for k in range(X.shape[0]):
        _aero_wrench(X[k], OM[k], W[k], rpos, spin, k_f, drag, cd_area, rho, inv_2rhoA, k_inflow,
                    inflow_torque, vi, max_iter, Tk, Vk, out[k])
        for i in range(n):
            T_out[k, i] = Tk[i]
            v_out[k, i] = vi[i]
            Vc_out[k, i] = Vk[i]


@nb.njit(cache=True, inline="always")
def _deriv_aero(x, om, mass, g, J, Jinv, kf, km, rpos, spin, Fw, Fb, Pb, Mb, wind, drag, cd_area, rho,
                inv_2rhoA, k_inflow, inflow_torque, vi, max_iter, Tn, Vn, fa, out):
    """:func:`_deriv` plus the aerodynamic wrench (:func:`_aero_wrench`)."""
    _deriv(x, om, mass, g, J, Jinv, kf, km, rpos, spin, Fw, Fb, Pb, Mb, out)
    _aero_wrench(x, om, wind, rpos, spin, kf, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque,
                vi, max_iter, Tn, Vn, fa)
    out[3] += fa[0] / mass
    out[4] += fa[1] / mass
    out[5] += fa[2] / mass
    for i in range(3):
        out[10 + i] += Jinv[i, 0] * fa[3] + Jinv[i, 1] * fa[4] + Jinv[i, 2] * fa[5]


@nb.njit(cache=True)
def _integrate_aero(x, om, cmd, dt, mass, g, J, Jinv, kf, km, rpos, spin, tau_up, tau_dn,
                    Fw, Fb, Pb, Mb, wind, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque, vi,
                    max_iter, traj_x, traj_om):
    """:func:`_integrate` with aerodynamics; ``wind`` (N, S, 3) held over each step, ``vi`` (N, n) the
    induced velocities kept between steps (each RK4 stage starts Newton from the previous stage's)."""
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
    Tn = np.empty(n)
    Vn = np.empty(n)
    fa = np.empty(6)
    for b in range(N):
        vb = vi[b]
        for s in range(S):
            xb = x[b]
            ob = om[b]
            ws = wind[b, s]
            _motor(ob, cmd[b], 0.5 * dt, tau_up, tau_dn, omh)
            _motor(ob, cmd[b], dt, tau_up, tau_dn, om1)
            _deriv_aero(xb, ob, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s],
                        ws, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque, vb, max_iter, Tn, Vn,
                        fa, k1)
            for i in range(13):
                xt[i] = xb[i] + 0.5 * dt * k1[i]
            _deriv_aero(xt, omh, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s],
                        ws, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque, vb, max_iter, Tn, Vn,
                        fa, k2)
            for i in range(13):
                xt[i] = xb[i] + 0.5 * dt * k2[i]
            _deriv_aero(xt, omh, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s],
                        ws, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque, vb, max_iter, Tn, Vn,
                        fa, k3)
            for i in range(13):
                xt[i] = xb[i] + dt * k3[i]
            _deriv_aero(xt, om1, mass, g, J, Jinv, kf, km, rpos, spin, Fw[b, s], Fb[b, s], Pb, Mb[b, s],
                        ws, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque, vb, max_iter, Tn, Vn,
                        fa, k4)
            _rk4_finish(xb, ob, om1, k1, k2, k3, k4, dt, traj_x, traj_om, b, s)


_AERO_ARGS: dict[tuple[int, int], tuple] = {}


def _aero_args(params: VehicleParams, aero):
    """The aerodynamic arguments of the compiled kernels, in order (cached per (vehicle, aero) pair:
    the cache holds both objects, so their ids cannot be reused while they are in it)."""
    key = (id(params), id(aero))
    hit = _AERO_ARGS.get(key)
    if hit is not None and hit[0] is params and hit[1] is aero:
        return hit[2]
    args = (np.asarray(aero.rotor_drag, dtype=float), aero.cd_area, aero.rho,
            1.0 / (2.0 * aero.rho * params.rotor_area), aero.k_inflow, aero.inflow_torque)
    if len(_AERO_ARGS) > 64:
        _AERO_ARGS.clear()
    _AERO_ARGS[key] = (params, aero, args)
    return args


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
    cmd = np.clip(omega_cmd, params.omega_min, params.omega_max)
    if aero is None:
        _integrate(x, omega, np.ascontiguousarray(cmd, dtype=float), float(dt), params.mass, params.g,
                   params.J, params.J_inv, params.k_f, params.k_m, params.r_B, params.spin,
                   params.tau_motor_up, params.tau_motor_down, F_W, F_B, P_B, M_B, tx, to)
    else:
        wind = np.zeros((N, S, 3)) if wind_W is None else np.ascontiguousarray(wind_W, dtype=float)
        if v_induced is None:  # a fresh warm start at the hover values (not kept)
            v_induced = np.abs(omega) * math.sqrt(params.k_f / (2.0 * aero.rho * params.rotor_area))
        _integrate_aero(x, omega, np.ascontiguousarray(cmd, dtype=float), float(dt), params.mass,
                        params.g, params.J, params.J_inv, params.k_f, params.k_m, params.r_B, params.spin,
                        params.tau_motor_up, params.tau_motor_down, F_W, F_B, P_B, M_B, wind,
                        *_aero_args(params, aero), v_induced, MAX_ITER_STEP, tx, to)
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
    _aero_truth_batch(X, OM, W, params.r_B, params.spin, params.k_f, *_aero_args(params, aero),
                     np.ascontiguousarray(v_induced0, dtype=float), MAX_ITER_OBSERVE, T, v, Vc, out)
    Pa = T * (v + Vc)
    return {"f_aero_W": out[:, :3], "m_aero_B": out[:, 3:], "thrust": T, "v_induced": v, "V_c": Vc,
            "aero_power": Pa, "power": aero.motor.electrical_power(Pa)}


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
        _aero_truth_batch(np.ascontiguousarray(x, dtype=float).reshape(1, 13),
                          np.ascontiguousarray(omega, dtype=float).reshape(1, p.n_rotors), W, p.r_B, p.spin,
                          p.k_f, *_aero_args(p, a), self.v_induced[0], MAX_ITER_OBSERVE, T, v, Vc, out)
        Pa = T[0] * (v[0] + Vc[0])
        return {"f_aero_W": out[0, :3].copy(), "m_aero_B": out[0, 3:].copy(), "thrust": T[0].copy(),
                "v_induced": v[0].copy(), "V_c": Vc[0].copy(), "aero_power": Pa,
                "power": np.maximum(Pa, 0.0) / a.motor.eta + a.motor.p_idle}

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

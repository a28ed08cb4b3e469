"""Compiled (numba) kernels: every hot loop of the plants and of the estimator, in one file.

Why one file: numba's on-disk cache (``cache=True``) is checked against the source file of
each kernel only. A cached kernel that calls a kernel defined in *another* file keeps the
callee it was compiled with after that file changes (numba does not track the dependency),
so every kernel here that calls another has it beside it, in this file. The modules that
own the physics keep their Python API and documentation and call these:
:mod:`aerowrench.plant.dynamics` (the built-in plant), :mod:`aerowrench.plant.mujoco`
(its motor model and attitude matrix), :mod:`aerowrench.aero.model` (the estimator's
aerodynamic model) and :mod:`aerowrench.estimation.wind` (the wind filter).

Each piece of physics is written once:

- :func:`quat_to_rotmat9` -- ``R_WB`` of the unit quaternion ``q_WB`` (w, x, y, z), as
  9 scalars (:func:`quat_to_rotmat_into`, :func:`quat_to_rotmat_nb`: into / as a (3, 3)
  array). The readable numpy reference is :func:`aerowrench.rotations.quat_to_rotmat`;
  tests/test_rotations.py checks that both give the same matrix to the last bit (and
  :func:`quat_mul_nb` the same product as :func:`aerowrench.rotations.quat_mul`);
- :func:`motor_lag` -- the plants' first-order motor model in closed form,
  ``ϖ(s) = c + (ϖ₀ - c) exp(-s/τ)`` (τ_up speeding up, τ_down slowing, τ <= 0 ideal), used by
  the RK4 driver (at the middle and the end of each step) and, through
  :func:`motor_lag_series` (at every half step of a control period), by the MuJoCo plant;
- the built-in plant (SPEC §2, §5; module doc of :mod:`aerowrench.plant.dynamics`): the
  rigid-body derivative :func:`rigid_body_deriv`, the per-rotor inflow solve
  :func:`plant_rotor_inflow` (the plant's blade-element/momentum model at each hub), the
  aerodynamic wrench :func:`plant_aero_wrench`, and the one RK4 driver :func:`rk4_integrate`
  (with or without aerodynamics);
- the estimator's aerodynamic model (:class:`aerowrench.aero.model.EstimatorAeroModel`: lumped
  at the CoM, fitted, deliberately a different model from the plant's): its inflow solve
  :func:`est_rotor_inflow`, the wrench and electrical power of one sample :func:`est_model`
  (and along samples, :func:`est_model_batch`), and the wind filter's steps
  :func:`wind_prep` / :func:`wind_ekf_step` (:mod:`aerowrench.estimation.wind`).

The numpy references the tests compare these with: ``quat_to_rotmat`` (rotations),
``state_derivative`` (plant.dynamics, solved by scipy in tests/plant/test_dynamics.py),
:func:`aerowrench.aero.rotor.thrust_with_inflow` (the plant's rotor model with its own
solver, tests/plant/test_aero_plant.py) and a numpy transcription of the estimator's model
(tests/estimation/test_wind_estimation.py).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "quat_to_rotmat9",
    "quat_to_rotmat_into",
    "quat_to_rotmat_nb",
    "quat_mul_nb",
    "motor_lag",
    "motor_lag_series",
    "rigid_body_deriv",
    "plant_rotor_inflow",
    "plant_aero_wrench",
    "plant_aero_truth_batch",
    "rk4_integrate",
    "est_rotor_inflow",
    "est_model",
    "est_model_batch",
    "wind_prep",
    "wind_ekf_step",
    "observer_run",
]


# =========================================================================== shared helpers


@nb.njit(cache=True, inline="always")
def quat_to_rotmat9(qw, qx, qy, qz):
    """``R_WB`` of the unit quaternion ``(qw, qx, qy, qz)``, row by row: ``(r00, r01, ..., r22)``."""
    return (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy),
            2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx),
            2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy))


@nb.njit(cache=True)
def quat_to_rotmat_into(q, R):
    """Write ``R_WB`` (3, 3) of ``q`` (4,) (w, x, y, z) into ``R``."""
    (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1],
     R[2, 2]) = quat_to_rotmat9(q[0], q[1], q[2], q[3])


@nb.njit(cache=True)
def quat_to_rotmat_nb(q):
    """``R_WB`` (3, 3) of one quaternion ``q`` (4,) (w, x, y, z): a new array."""
    R = np.empty((3, 3))
    quat_to_rotmat_into(q, R)
    return R


@nb.njit(cache=True)
def quat_mul_nb(p, q):
    """Hamilton product ``p ⊗ q`` (4,) of two quaternions (4,) (w, x, y, z): a new array.

    The numpy reference is :func:`aerowrench.rotations.quat_mul` (tests/test_rotations.py
    checks they agree to the last bit).
    """
    out = np.empty(4)
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    return out


@nb.njit(cache=True)
def motor_lag(om0, cmd, s, tau_up, tau_dn, out):
    """Rotor speeds ``out`` (n,) a time ``s`` after ``om0`` (n,) with the command ``cmd`` (n,) held."""
    for i in range(om0.shape[0]):
        tau = tau_up if cmd[i] > om0[i] else tau_dn
        if tau <= 0.0:
            out[i] = cmd[i]
        else:
            out[i] = cmd[i] + (om0[i] - cmd[i]) * math.exp(-s / tau)


@nb.njit(cache=True, inline="always")
def _motor_lag_steps(om0, cmd, tau_up, tau_dn, e_up_h, e_dn_h, e_up, e_dn, out_h, out):
    """:func:`motor_lag` at half a step (``out_h``) and a whole step (``out``), the decay factors
    ``exp(-s/τ)`` given (``_h``: of the half step): one step's rotor speeds in :func:`rk4_integrate`,
    whose command is held over the call, so the four factors are the same at every step."""
    for i in range(om0.shape[0]):
        up = cmd[i] > om0[i]
        tau = tau_up if up else tau_dn
        if tau <= 0.0:
            out_h[i] = cmd[i]
            out[i] = cmd[i]
        else:
            out_h[i] = cmd[i] + (om0[i] - cmd[i]) * (e_up_h if up else e_dn_h)
            out[i] = cmd[i] + (om0[i] - cmd[i]) * (e_up if up else e_dn)


@nb.njit(cache=True)
def motor_lag_series(om0, cmd, s, tau_up, tau_dn, out):
    """Rotor speeds ``out`` (K, n) at the times ``s`` (K,) after ``om0`` (n,): :func:`motor_lag` at each."""
    for k in range(s.shape[0]):
        motor_lag(om0, cmd, s[k], tau_up, tau_dn, out[k])


# =========================================================================== built-in plant


@nb.njit(cache=True, fastmath=False, inline="always")
def rigid_body_deriv(x, om, mass, g, J, Jinv, kf, km, rpos, spin, Fw, Fb, Pb, Mb, out):
    """Derivative ``out`` (13,) of the state ``x`` (13,) at rotor speeds ``om`` (n,) (SPEC §2, eq. 1-3).

    Nominal rotors (``T = k_f ϖ²`` along ``-z_B`` at the hubs, ``Q = s_i k_m ϖ²``) and the external
    wrench of world forces ``Fw`` and body forces ``Fb`` (D, 3) at ``Pb`` (D, 3) plus the torque ``Mb``.
    Inlined into :func:`rk4_integrate` (four calls a step with fifteen arguments each: as calls,
    the aerodynamic plant's 2000 control steps of ten physics steps took 9.3 ms against 7.2).
    """
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotmat9(qw, qx, qy, qz)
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


@nb.njit(cache=True, inline="always")
def _plant_inflow_residual(v, V_c, V_xy, c0, a, inv_2rhoA):
    """``g(v) = v·sqrt(V_xy² + (V_c + v)²) - max(T(v), 0)/(2ρA)``, ``T(v) = c0 - a v``, and ``dg/dv``."""
    u = V_c + v
    S = math.sqrt(V_xy * V_xy + u * u)
    T = c0 - a * v
    dg = S + (v * u / S if S > 0.0 else 0.0)
    if T > 0.0:
        return v * S - T * inv_2rhoA, dg + a * inv_2rhoA
    return v * S, dg


#: the physics steps' Newton solves stop once a step is below this fraction of the hover induced
#: velocity ``v_h0``: Newton converges quadratically (the error after a step is about ``δ²/(2 v_h0)``),
#: so the solution is within about 1e-10 relative, far below the integrator's own error, and a
#: warm-started solve mostly needs one evaluation instead of two or three. The truth
#: (:func:`plant_aero_truth_batch`) solves to the residual tolerance.
STAGE_NEWTON_STOP = 1e-5


@nb.njit(cache=True, inline="always")
def plant_rotor_inflow(om, V_c, V_xy, v0, k_f, k_inflow, inv_2rhoA, max_iter, sqk=-1.0, step_stop=0.0):
    """The plant's thrust (N) and induced velocity (m/s) of one rotor at speed ``om`` (rad/s).

    ``v0`` is the starting induced velocity (a previous solution; <= 0: the hover value).
    Newton's method on ``g(v)`` (:func:`_plant_inflow_residual`), safeguarded by bisection in a
    bracket, stopping when ``|g| <= 1e-13 v_h0²`` (about 1e-13 relative in ``v``), when a Newton
    step is below ``step_stop · v_h0`` (0: never), or after ``max_iter`` steps. The bracket keeps
    the flow through the disc downward, ``V_c + v >= 0`` (there ``g`` is increasing and convex, so
    the root is unique and Newton converges from any start): the normal working state, continued
    smoothly into the vortex-ring state. Only where that has no root (fast descent with edgewise
    speed) the bracket is ``[0, -V_c]``. ``sqk`` is ``sqrt(k_f/(2ρA))`` if known (< 0: computed).
    """
    w = abs(om)
    T0 = k_f * w * w
    vh2 = T0 * inv_2rhoA  # v_h0²
    vh = w * sqk if sqk >= 0.0 else math.sqrt(vh2)
    a = k_inflow * w
    c0 = T0 + a * vh - a * V_c  # T(v) = c0 - a v
    tol = 1e-13 * vh2 + 1e-300
    stop = step_stop * vh
    lo = -V_c if V_c < 0.0 else 0.0
    hi = math.inf  # g(hi) >= 0; its first finite value only when a step leaves the bracket
    if lo > 0.0 and _plant_inflow_residual(lo, V_c, V_xy, c0, a, inv_2rhoA)[0] > 0.0:
        hi = lo
        lo = 0.0
    v = v0 if v0 > 0.0 else vh
    if v < lo:
        v = lo
    elif v > hi:
        v = hi
    for _ in range(max_iter):
        g, dg = _plant_inflow_residual(v, V_c, V_xy, c0, a, inv_2rhoA)
        if abs(g) <= tol:
            break
        if g < 0.0:
            lo = v
        else:
            hi = v
        vn = v - g / dg if dg > 0.0 else -1.0
        if not (lo < vn < hi):
            if hi == math.inf:
                hi = math.sqrt(max(c0, 0.0) * inv_2rhoA) + (-V_c if V_c < 0.0 else 0.0)
                if hi <= lo:
                    hi = lo + vh + 1.0
            vn = 0.5 * (lo + hi)
        if (hi < math.inf and hi - lo <= 1e-15 * (1.0 + hi)) or abs(vn - v) <= stop:
            v = vn
            break
        v = vn
    T = c0 - a * v
    if T < 0.0:
        T = 0.0
    return T, v


@nb.njit(cache=True, inline="always")
def plant_aero_wrench(x, om, wind, rpos, spin, k_f, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque,
                      vi, max_iter, T_out, Vc_out, out, step_stop=0.0):
    """The plant's aerodynamic wrench at state ``x`` (13,), rotor speeds ``om`` (n,), wind ``wind`` (3,).

    ``vi`` (n,) holds the starting induced velocities and is overwritten with the solution
    (``step_stop``: :func:`plant_rotor_inflow`'s);
    ``T_out``/``Vc_out`` (n,) receive each rotor's thrust and axial speed; ``out`` (6,)
    receives ``(f_aero_W, m_aero_B)``.
    """
    sqk = math.sqrt(k_f * inv_2rhoA)
    wx, wy, wz = x[10], x[11], x[12]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotmat9(x[6], x[7], x[8], x[9])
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
        T, v = plant_rotor_inflow(w, V_c, V_xy, vi[i], k_f, k_inflow, inv_2rhoA, max_iter, sqk, step_stop)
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
def plant_aero_truth_batch(X, OM, W, rpos, spin, k_f, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque,
                           vi0, max_iter, T_out, v_out, Vc_out, out):
    """:func:`plant_aero_wrench` along a trajectory ``X`` (K, 13), ``OM`` (K, n), ``W`` (K, 3), warm-started
    sample to sample from ``vi0`` (n,); fills ``T_out``, ``v_out``, ``Vc_out`` (K, n) and ``out`` (K, 6)."""
    n = OM.shape[1]
    buf = np.empty(3 * n)  # one allocation (a closed loop calls this once per control step)
    vi = buf[0:n]
    Tk = buf[n:2 * n]
    Vk = buf[2 * n:3 * n]
    vi[:] = vi0
    for k in range(X.shape[0]):
        plant_aero_wrench(X[k], OM[k], W[k], rpos, spin, k_f, drag, cd_area, rho, inv_2rhoA, k_inflow,
                          inflow_torque, vi, max_iter, Tk, Vk, out[k])
        for i in range(n):
            T_out[k, i] = Tk[i]
            v_out[k, i] = vi[i]
            Vc_out[k, i] = Vk[i]


@nb.njit(cache=True, inline="always")
def _add_wrench(out, fa, mass, Jinv):
    """Add the wrench ``fa`` = (f_W (3,), m_B (3,)) to the state derivative ``out`` (13,)."""
    out[3] += fa[0] / mass
    out[4] += fa[1] / mass
    out[5] += fa[2] / mass
    for i in range(3):
        out[10 + i] += Jinv[i, 0] * fa[3] + Jinv[i, 1] * fa[4] + Jinv[i, 2] * fa[5]


@nb.njit(cache=True)
def rk4_integrate(x, om, cmd, dt, mass, g, J, Jinv, kf, km, rpos, spin, tau_up, tau_dn, Fw, Fb, Pb, Mb,
                  wind, drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque, vi, max_iter,
                  traj_x, traj_om):
    """The plant's RK4 driver: ``S`` fixed steps of a batch of ``N`` vehicles, in place.

    ``x`` (N, 13), ``om`` (N, n) rotor speeds (the motor lag in closed form, :func:`motor_lag`,
    at the start, middle and end of each step), ``cmd`` (N, n) held; forces ``Fw``, ``Fb``
    (N, S, D, 3) at ``Pb`` (D, 3), torques ``Mb`` (N, S, 3), held over each step. With the wind
    ``wind`` (N, S, 3), held over each step, the aerodynamic wrench (:func:`plant_aero_wrench`) is
    evaluated once per step, at its midpoint (the state predicted with the previous step's wrench;
    at a call's first step, with the wrench at its start), and held over the four stages, like the
    applied forces: second order in the step for the aerodynamics. The induced velocities ``vi``
    (N, n) are kept between steps and calls: each solve starts Newton from the previous one's
    solution, extrapolated linearly from the last two within a call (the command is held over a
    call, so the rotor speeds and the state are smooth there).
    ``wind`` None: the rigid body alone (numba prunes the aerodynamic branch; ``vi`` and the
    coefficients are not read). ``traj_x`` (N, S, 13) and ``traj_om`` (N, S, n) receive every step
    unless they are empty (S = 0 on axis 1).

    One midpoint solve per step instead of one at each of the four stages makes the aerodynamic
    plant about 2.4 times faster (0.40 against 0.94 µs per step, one vehicle). The two differ by
    at most 1.3 µm in position, 3 µm/s in velocity and 63 µN in aerodynamic force (of 4 N) over 60 s
    of hover in moderate Dryden turbulence (``dryden_hover``); tumbling open loop for 2 s in a
    4 ± 3 m/s gust, 23 µm (the stage-wise solve: 0.5 µm), and halving the step divides it by four
    (``tests/plant/test_aero_plant.py``).
    """
    N = x.shape[0]
    S = Fw.shape[1]
    n = om.shape[1]
    # the scratch in one allocation (this runs once per control step of a closed loop)
    buf = np.empty(65 + 6 * n + 6)
    k1 = buf[0:13]
    k2 = buf[13:26]
    k3 = buf[26:39]
    k4 = buf[39:52]
    xt = buf[52:65]
    omh = buf[65:65 + n]
    om1 = buf[65 + n:65 + 2 * n]
    Tn = buf[65 + 2 * n:65 + 3 * n]
    Vn = buf[65 + 3 * n:65 + 4 * n]
    fa = buf[65 + 4 * n:65 + 4 * n + 6]
    v1 = buf[71 + 4 * n:71 + 5 * n]  # the last two midpoint solves' induced velocities
    v2 = buf[71 + 5 * n:71 + 6 * n]
    # the motor lag's decay factors (motor_lag's, the same expressions), computed once
    h = 0.5 * dt
    e_up_h = math.exp(-h / tau_up) if tau_up > 0.0 else 0.0
    e_dn_h = math.exp(-h / tau_dn) if tau_dn > 0.0 else 0.0
    e_up = math.exp(-dt / tau_up) if tau_up > 0.0 else 0.0
    e_dn = math.exp(-dt / tau_dn) if tau_dn > 0.0 else 0.0
    for b in range(N):
        xb = x[b]
        ob = om[b]
        for s in range(S):
            Fws, Fbs, Mbs = Fw[b, s], Fb[b, s], Mb[b, s]
            _motor_lag_steps(ob, cmd[b], tau_up, tau_dn, e_up_h, e_dn_h, e_up, e_dn, omh, om1)
            rigid_body_deriv(xb, ob, mass, g, J, Jinv, kf, km, rpos, spin, Fws, Fbs, Pb, Mbs, k1)
            if wind is not None:
                # the aerodynamic wrench at the step's midpoint, the state predicted with the previous
                # step's (at the call's first step: the wrench at its start)
                if s == 0:
                    plant_aero_wrench(xb, ob, wind[b, s], rpos, spin, kf, drag, cd_area, rho, inv_2rhoA,
                                      k_inflow, inflow_torque, vi[b], max_iter, Tn, Vn, fa, STAGE_NEWTON_STOP)
                    for i in range(n):
                        v2[i] = vi[b, i]
                else:
                    # Newton starts from the induced velocities extrapolated linearly from the last
                    # two solves (the motor lag and the state are smooth within a call): the first
                    # step is then mostly below the stop, one evaluation instead of two. (At the
                    # second step the last two are half a step apart.)
                    for i in range(n):
                        v1[i] = vi[b, i]
                        vi[b, i] = vi[b, i] + (vi[b, i] - v2[i]) * (2.0 if s == 1 else 1.0)
                        v2[i] = v1[i]
                for i in range(13):
                    xt[i] = k1[i]
                _add_wrench(xt, fa, mass, Jinv)
                for i in range(13):
                    xt[i] = xb[i] + 0.5 * dt * xt[i]
                plant_aero_wrench(xt, omh, wind[b, s], rpos, spin, kf, drag, cd_area, rho, inv_2rhoA,
                                  k_inflow, inflow_torque, vi[b], max_iter, Tn, Vn, fa, STAGE_NEWTON_STOP)
                _add_wrench(k1, fa, mass, Jinv)
            for i in range(13):
                xt[i] = xb[i] + 0.5 * dt * k1[i]
            rigid_body_deriv(xt, omh, mass, g, J, Jinv, kf, km, rpos, spin, Fws, Fbs, Pb, Mbs, k2)
            if wind is not None:
                _add_wrench(k2, fa, mass, Jinv)
            for i in range(13):
                xt[i] = xb[i] + 0.5 * dt * k2[i]
            rigid_body_deriv(xt, omh, mass, g, J, Jinv, kf, km, rpos, spin, Fws, Fbs, Pb, Mbs, k3)
            if wind is not None:
                _add_wrench(k3, fa, mass, Jinv)
            for i in range(13):
                xt[i] = xb[i] + dt * k3[i]
            rigid_body_deriv(xt, om1, mass, g, J, Jinv, kf, km, rpos, spin, Fws, Fbs, Pb, Mbs, k4)
            if wind is not None:
                _add_wrench(k4, fa, mass, Jinv)
            # combine the stages, renormalise the quaternion, take the step's rotor speeds, record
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


# =========================================================================== estimator's model


@nb.njit(cache=True, inline="always")
def _est_newton(vi, V_c, V2, c0, a, c):
    """One Newton step on Glauert's equation at the thrust ``T(v) = c0 - a v`` (:func:`est_rotor_inflow`)."""
    u = V_c + vi
    S = math.sqrt(V2 + u * u)
    T = c0 - a * vi
    pos = T > 0.0
    g = vi * S - (T if pos else 0.0) * c
    dg = S + vi * u / max(S, 1e-12) + (a * c if pos else 0.0)
    return max(vi - g / max(dg, 1e-12), 0.0)


#: the estimator's inflow solve stops after a Newton step below this fraction of the new ``v_i``:
#: the error left is then at the rounding (about the step squared over ``v_i`` where Newton
#: converges quadratically, at most about the step where it converges slowly, in fast descent),
#: and further steps only move ``v_i`` by a rounding step; in hover with a few m/s of wind, four
#: or five steps instead of the eight of :data:`aerowrench.aero.model.INFLOW_NEWTON`. (1e-9 left up to
#: ~1e-10 in slow convergence: central differences of airspeeds a rounding apart then differ
#: visibly. Relative to ``v_i``, not ``v_h0``: a ``v_i`` on its way to 0, fast climb, goes on to 0.)
INFLOW_STEP_STOP = 1e-12


@nb.njit(cache=True, inline="always")
def est_rotor_inflow(w, V_c, V2, k_f, c, k_inflow, nit):
    """The estimator's thrust ``T`` (N), hover induced velocity ``v_h0`` and induced velocity ``v_i`` (m/s).

    One rotor at speed ``w`` = ``|ϖ|`` (rad/s) in the airspeed of the CoM: axial ``V_c`` (m/s, + in
    climb), in-plane ``V2`` = ``V_xy²``; ``c = 1/(2ρA)``. ``T = max(0, k_f ϖ² - k_λ ϖ (V_c + v_i -
    v_h0))`` with ``v_i`` from Glauert's equation at that thrust: ``T`` eliminated, at most ``nit``
    Newton steps (:func:`_est_newton`) from the hover value, stopping after a step of at most
    :data:`INFLOW_STEP_STOP` times the new ``v_i`` (normal working state only).
    """
    T0 = k_f * w * w
    vh0 = math.sqrt(T0 * c)
    a = k_inflow * w
    c0 = T0 + a * (vh0 - V_c)
    vi = vh0
    for _ in range(nit):
        vn = _est_newton(vi, V_c, V2, c0, a, c)
        d = abs(vn - vi)
        vi = vn
        if d <= INFLOW_STEP_STOP * vn:
            break
    return max(c0 - a * vi, 0.0), vh0, vi


@nb.njit(cache=True, inline="always")
def _est_body_drag(v, rho, cd_area, f, m):
    """Start of :func:`est_model`: ``f`` = the body drag, ``m`` = 0; returns ``(V_c, V_xy²)``."""
    Vc = -v[2]
    V2 = v[0] * v[0] + v[1] * v[1]
    sp = math.sqrt(V2 + v[2] * v[2])
    f[0] = -0.5 * rho * cd_area * sp * v[0]
    f[1] = -0.5 * rho * cd_area * sp * v[1]
    f[2] = -0.5 * rho * cd_area * sp * v[2]
    m[0] = 0.0
    m[1] = 0.0
    m[2] = 0.0
    return Vc, V2


@nb.njit(cache=True, inline="always")
def _est_rotor_add(i, wi, T, vi, Vc, v, k_f, rpos, d_xy, d_z, f, m):
    """Rotor ``i``'s part of :func:`est_model` added to ``f``, ``m``; returns its ideal power ``P_a`` (W)."""
    fx = -wi * d_xy * v[0]
    fy = -wi * d_xy * v[1]
    fz = -wi * d_z * v[2] - (T - k_f * wi * wi)
    f[0] += fx
    f[1] += fy
    f[2] += fz
    rx, ry, rz = rpos[i, 0], rpos[i, 1], rpos[i, 2]
    m[0] += ry * fz - rz * fy
    m[1] += rz * fx - rx * fz
    m[2] += rx * fy - ry * fx
    return T * (vi + Vc)


@nb.njit(cache=True)
def est_model(w, v, k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit, f, m, P, rotor):
    """The estimator's aerodynamic model at one sample (:class:`~aerowrench.aero.model.EstimatorAeroModel`).

    Rotor speeds ``w`` (n,) rad/s, airspeed ``v`` (3,) m/s body FRD. Fills the aerodynamic force
    ``f`` (3,) N and torque about the CoM ``m`` (3,) N·m (body frame: rotor drag
    ``-|ϖ_i| diag(d_xy, d_xy, d_z) v`` and the thrust change at the hubs, body drag
    ``-½ρ C_D A ‖v‖ v`` at the CoM), the electrical powers ``P`` (n,) W ``P_idle + P_a/η``, and per
    rotor ``rotor`` (n, 4), unless None: thrust (N), ``v_h0``, ``v_i`` (m/s) and ideal power
    ``P_a = T (v_i + V_c)`` (W).
    """
    n = w.shape[0]
    c = 1.0 / (2.0 * rho * area)
    Vc, V2 = _est_body_drag(v, rho, cd_area, f, m)
    for i in range(n):
        wi = abs(w[i])
        T, vh0, vi = est_rotor_inflow(wi, Vc, V2, k_f, c, k_inflow, nit)
        Pa = _est_rotor_add(i, wi, T, vi, Vc, v, k_f, rpos, d_xy, d_z, f, m)
        P[i] = p_idle + Pa / eta
        if rotor is not None:
            rotor[i, 0] = T
            rotor[i, 1] = vh0
            rotor[i, 2] = vi
            rotor[i, 3] = Pa


@nb.njit(cache=True)
def est_model_batch(W, V, k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit,
                    f, m, P, rotor):
    """:func:`est_model` at each of ``K`` samples: ``W`` (K, n), ``V`` (K, 3); ``f``, ``m`` (K, 3),
    ``P`` (K, n), ``rotor`` (K, n, 4)."""
    for k in range(W.shape[0]):
        est_model(W[k], V[k], k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit,
                  f[k], m[k], P[k], rotor[k])


@nb.njit(cache=True)
def _est_inflow_lockstep(w, VV, K, k_f, c, k_inflow, nit, L):
    """:func:`est_rotor_inflow` of every rotor ``w`` (n,) at each of the airspeeds ``VV[:K]`` (K, 3).

    The ``K n`` Newton iterations run side by side (each the same operations and the same stopping
    rule as the rotor's own solve, so the same numbers to the last bit, but independent chains the
    processor overlaps; a chain that has stopped is carried unchanged until every one has).
    ``L`` (6, >= K n) scratch; on return ``L[0, k n + i]`` is ``v_i`` and ``L[5, k n + i]`` ``T``.
    """
    n = w.shape[0]
    VI, C0, AA, VC, V2, ST = L[0], L[1], L[2], L[3], L[4], L[5]
    for k in range(K):
        Vc = -VV[k, 2]
        v2 = VV[k, 0] * VV[k, 0] + VV[k, 1] * VV[k, 1]
        for i in range(n):
            j = k * n + i
            wi = abs(w[i])
            T0 = k_f * wi * wi
            vh0 = math.sqrt(T0 * c)
            a = k_inflow * wi
            C0[j] = T0 + a * (vh0 - Vc)
            AA[j] = a
            VC[j] = Vc
            V2[j] = v2
            VI[j] = vh0
            ST[j] = 1.0
    nk = K * n
    for _ in range(nit):
        # ST[j] < 0: chain j has stopped (its own solve left the loop there)
        left = 0
        for j in range(nk):
            vo = VI[j]
            vn = _est_newton(vo, VC[j], V2[j], C0[j], AA[j], c)
            live = ST[j] > 0.0
            stops = abs(vn - vo) <= INFLOW_STEP_STOP * vn
            VI[j] = vn if live else vo
            ST[j] = -1.0 if stops else ST[j]
            left += 1 if (live and not stops) else 0
        if left == 0:
            break
    TT = L[5]
    for j in range(nk):
        TT[j] = max(C0[j] - AA[j] * VI[j], 0.0)


@nb.njit(cache=True, inline="always")
def _est_model_solved(w, v, L, k, k_f, rho, rpos, d_xy, d_z, cd_area, eta, p_idle, f, m, P):
    """:func:`est_model` at airspeed ``v`` (3,) from the inflow solved by :func:`_est_inflow_lockstep`
    at that airspeed (index ``k``): the same numbers."""
    n = w.shape[0]
    Vc, V2 = _est_body_drag(v, rho, cd_area, f, m)
    for i in range(n):
        wi = abs(w[i])
        Pa = _est_rotor_add(i, wi, L[5, k * n + i], L[0, k * n + i], Vc, v, k_f, rpos, d_xy, d_z, f, m)
        P[i] = p_idle + Pa / eta


@nb.njit(cache=True, inline="always")
def _est_rotation_torque(w, wb, v, rpos, L, c, d_xy, d_z, m):
    """Adds to ``m`` (3,) the torque (N·m, body) of the hub velocities ``w_B × r_i`` (``wb`` (3,) rad/s):
    the model lumps every rotor at the airspeed of the CoM ``v``, but a rotating vehicle's hubs move
    through the air, which damps the rotation (rolling at 2 rad/s, 0.041 N·m on the seed vehicle).
    To first order in the hub velocity: each rotor's thrust change through its inflow (solved at
    ``v`` in ``L``, index 0, :func:`_est_inflow_lockstep`; ``c = 1/(2ρA)``), from the axial
    velocity and from the in-plane airspeed's change, and its rotor drag (``d_xy``, ``d_z``). The
    force they make sums to about zero (hubs around the CoM), so only the torque is added."""
    n = w.shape[0]
    for i in range(n):
        rx, ry, rz = rpos[i, 0], rpos[i, 1], rpos[i, 2]
        dx = wb[1] * rz - wb[2] * ry
        dy = wb[2] * rx - wb[0] * rz
        dz = wb[0] * ry - wb[1] * rx
        wi = abs(w[i])
        vi, a, Vc, V2, T = L[0, i], L[2, i], L[3, i], L[4, i], L[5, i]
        dT = 0.0
        if T > 0.0:
            u = Vc + vi
            S = max(math.sqrt(V2 + u * u), 1e-12)
            dg = S + vi * u / S + a * c
            dv_dVc = -(vi * u / S + a * c) / dg
            dv_dV2 = -(0.5 * vi / S) / dg
            # the axial speed changes by -dz (V_c = -v_z), V_xy² by 2 (v_x dx + v_y dy)
            dT = a * (1.0 + dv_dVc) * dz - a * dv_dV2 * 2.0 * (v[0] * dx + v[1] * dy)
        fx = -wi * d_xy * dx
        fy = -wi * d_xy * dy
        fz = -wi * d_z * dz - dT
        m[0] += ry * fz - rz * fy
        m[1] += rz * fx - rx * fz
        m[2] += rx * fy - ry * fx


@nb.njit(cache=True)
def _lu_factor(A, nn, piv):
    """LU factorisation with partial pivoting of ``A[:nn, :nn]`` in place, row swaps in ``piv``."""
    for k in range(nn):
        p = k
        amax = abs(A[k, k])
        for i in range(k + 1, nn):
            if abs(A[i, k]) > amax:
                amax = abs(A[i, k])
                p = i
        piv[k] = p
        if amax == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        if p != k:
            for j in range(nn):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        d = A[k, k]
        for i in range(k + 1, nn):
            li = A[i, k] / d
            A[i, k] = li
            for j in range(k + 1, nn):
                A[i, j] -= li * A[k, j]


@nb.njit(cache=True)
def _lu_solve(A, nn, piv, b):
    """Solve ``A x = b`` in place in ``b[:nn]`` (1-D) with the factors of :func:`_lu_factor`."""
    for k in range(nn):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(nn):
        s = b[i]
        for j in range(i):
            s -= A[i, j] * b[j]
        b[i] = s
    for i in range(nn - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, nn):
            s -= A[i, j] * b[j]
        b[i] = s / A[i, i]


@nb.njit(cache=True, inline="always")
def _chol(A, nn):
    """Cholesky factor ``L`` of the symmetric ``A[:nn, :nn]`` in place (read: its lower triangle;
    written: ``L`` there); False, ``A`` half overwritten, where ``A`` is not positive definite."""
    for j in range(nn):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, nn):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / d
    return True


@nb.njit(cache=True, inline="always")
def _chol_fwd(A, nn, b):
    """``b[:nn] <- L⁻¹ b`` with the factor of :func:`_chol`."""
    for i in range(nn):
        s = b[i]
        for k in range(i):
            s -= A[i, k] * b[k]
        b[i] = s / A[i, i]


@nb.njit(cache=True, inline="always")
def _chol_solve(A, nn, b):
    """Solve ``A x = b`` in place in ``b[:nn]`` with the factor of :func:`_chol` (``L Lᵀ x = b``)."""
    _chol_fwd(A, nn, b)
    for i in range(nn - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, nn):
            s -= A[k, i] * b[k]
        b[i] = s / A[i, i]


@nb.njit(cache=True)
def _ring_slot(n, head, M):
    """A ring of ``M`` rows holding ``n`` from row ``head`` (the oldest): the row the next entry
    goes to, and the ring's ``n`` and ``head`` after it (the oldest overwritten when full)."""
    if n < M:
        return (head + n) % M, n + 1, head
    return head, n, (head + 1) % M


@nb.njit(cache=True)
def window_nis(ring, n, head):
    """The windowed onset test: ``(Σ y)ᵀ (Σ S)⁻¹ (Σ y)`` over ``n`` samples of ``ring`` (M, 9), each
    a force innovation ``y`` (3,, body) and its covariance ``S`` (xx, xy, xz, yy, yz, zz), from row
    ``head`` (the oldest) on, cyclically, oldest first; in the rotor plane (body x, y) only: the
    thrust and inflow model's error acts along the thrust and makes the axial innovations of
    successive samples correlated. A step that persists adds up over the window where independent
    innovations do not: without one it is chi-square with 2 dof, like one sample's in-plane NIS.
    0 where the summed covariance is not positive definite."""
    M = ring.shape[0]
    y0 = y1 = 0.0
    a = b = d = 0.0
    for i in range(n):
        r = ring[(head + i) % M]
        y0 += r[0]
        y1 += r[1]
        a += r[3]
        b += r[4]
        d += r[6]
    det = a * d - b * b
    if a <= 0.0 or det <= 0.0:
        return 0.0
    return (d * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det


@nb.njit(cache=True)
def _spd_quad(S, lo, nn, y, A, piv, b):
    """``yᵀ S[lo:lo+nn, lo:lo+nn]⁻¹ y`` for ``y`` (nn,); scratch ``A`` (>= nn, >= nn), ``b`` (>= nn,).

    ``‖L⁻¹ y‖²`` with the Cholesky factor ``L`` (an innovation covariance is positive definite: no
    pivoting, one triangular solve); LU with partial pivoting where it is not.
    """
    for i in range(nn):
        b[i] = y[i]
        for j in range(i + 1):
            A[i, j] = S[lo + i, lo + j]
    if _chol(A, nn):
        _chol_fwd(A, nn, b)
        s = 0.0
        for i in range(nn):
            s += b[i] * b[i]
        return s
    for i in range(nn):
        b[i] = y[i]
        for j in range(nn):
            A[i, j] = S[lo + i, lo + j]
    _lu_factor(A, nn, piv)
    _lu_solve(A, nn, piv, b)
    s = 0.0
    for i in range(nn):
        s += y[i] * b[i]
    return s


@nb.njit(cache=True, inline="always")
def _matmul_into(A, B, m, p, q, out):
    """``out[:m, :q] = A[:m, :p] @ B[:p, :q]`` (the filter's small products, summed in index order)."""
    for i in range(m):
        for j in range(q):
            s = 0.0
            for k in range(p):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@nb.njit(cache=True, inline="always")
def _selected_cov(A, sel, nr, M, Sa, HP, Pc, Rs):
    """``A[:nr, :nr]``: the innovation covariance of the selected rows ``sel[:nr]`` of the
    measurements (< ``M``: from ``Sa``) and of the pseudo-measurement on the seventh state (``M``:
    its variance ``Pc[6, 6] + Rs``, its cross terms ``HP[:, 6]``)."""
    for a in range(nr):
        ra = sel[a]
        for bb in range(nr):
            rb = sel[bb]
            if ra < M and rb < M:
                A[a, bb] = Sa[ra, rb]
            elif ra < M:
                A[a, bb] = HP[ra, 6]
            elif rb < M:
                A[a, bb] = HP[rb, 6]
            else:
                A[a, bb] = Pc[6, 6] + Rs[a]


@nb.njit(cache=True, inline="always")
def wind_ekf_work_size(n, nx):
    """Length of :func:`wind_ekf_step`'s scratch ``work`` (float64) for ``n`` rotors and ``nx`` states."""
    M = 3 + n
    return 42 * n + (23 + 7 * M + 2 * nx) * max(M + 1, nx) + 2 * (M + 1)


@nb.njit(cache=True)
def wind_ekf_step(x, Pc, q, dt, R, v_W, w, Pm, use_p, fm, fk, use_f, sig_p, sig_f, rel_f, gate_f,
                  k_f, rho, area, rpos, d_xy, d_z, cd_area, k_inflow, eta, p_idle, nit,
                  kf_veh, qg, bound, adapt, t_vz, sig_vz, v_drag, v_learn, out, work=None, v_hold=0.0,
                  qd_factor=1.0, drag_adapt=True, wb=None, inn=None):
    """Predict + update of the wind EKF (:mod:`aerowrench.estimation.wind`) on the estimator's model.

    The state ``x`` is the wind ``w_W`` (3,) or, with online adaptation, ``(w_W, ln g_T, ln g_P,
    ln s_R, z)`` (7,) or, with the drag learnt too, ``(w_W, ln g_T, ln g_P, ln s_R, z, ln s_B,
    ln g_λ)`` (9,), ``Pc`` their covariance:

    - ``g_T``, a gain on the force balance: the measured force ``m a_B - f_rotors`` is modelled as
      ``g_T f_aero + (g_T - 1) f_rotors`` (``f_rotors``: the nominal thrust ``Σ k_f ϖ²`` from
      ``kf_veh`` along ``-z_B``). A mass error is exactly this with ``g_T = m_model / m_true``; a
      thrust-coefficient error nearly (its aerodynamic force is not scaled);
    - ``g_P``, a gain on the electrical power above idle (motor and ESC efficiency);
    - ``s_R``, a scale on the in-plane rotor drag ``d_xy`` (with 7 entries, on the body drag too:
      one drag scale; it then learns nothing, the drag learning being off);
    - ``s_B``, a scale on the body drag ``C_D A``, and ``g_λ``, a gain on the inflow term ``k_λ``
      (the thrust's change with the airspeed): the drag and the inflow are told apart on a
      manoeuvre in steady wind (the rotor drag is linear in the airspeed, the body drag quadratic,
      so the force's oscillation around a circle is elongated along the wind by the body drag
      alone; the inflow term moves the vertical force), not in hover.

    The log-gains are random walks of intensity ``qg`` (3,) (1/s: ``g_T``, ``g_P``; the last for the
    drag scales and the inflow gain), clipped to ``±bound`` (3,, likewise);
    they are updated only where ``adapt`` and the force entered the update, held otherwise (their
    uncertainty still enters the innovations: a Schmidt update, Joseph form). In hover a steady
    vertical wind and the two gains are not told apart (two measurements, the vertical force and
    the powers, for three unknowns): the state's seventh entry is the vertical wind's running mean
    ``z`` (time constant ``t_vz``, s), and while the gains learn a pseudo-measurement ``z = 0``
    (1-sigma ``sig_vz`` m/s over ``t_vz``) lets the model's gains, not the vertical wind, take up
    what persists; vertical gusts, zero-mean, pass. Nothing is learnt at airspeeds above
    ``v_learn`` (m/s), where the model's own structural error grows with the airspeed. The drag
    scales and the inflow gain learn only at airspeeds of ``v_drag`` (m/s) or more (inf: never): at
    low airspeed drag and airspeed are a product with a vanishing gradient, and an EKF pulls such a
    scale to zero. They are held (a Schmidt update on them alone) while the horizontal ground speed
    ``|v_W,xy|`` is under ``v_hold`` (m/s): in steady wind the airspeed changes only where the ground
    velocity does, so hovering the force fixes only the product of a scale and the airspeed (learnt
    there, the scale drifts along that product).

    The force measurement is ``fm`` (3,) (N, body: ``m a_B - f_rotors``) less a contact force taken
    as known, ``fk`` (3,) (N, body; zeros: none): the update and its gate see ``fm - fk``.

    Returns in ``out`` (15,): the NIS of the measured force's innovation against the wind alone
    (``fm``, the known contact left in; the gate's, of ``fm - fk``, where ``fk`` is zero), the NIS of
    the update, whether the force was used, the model force (world: aerodynamic plus the
    force-balance gain's correction) and torque (body) at the updated state, the NIS of the power
    innovations, that correction ``(g_T - 1)(f_aero + f_rotors)`` (world, N), and the force-side
    contact test's NIS: the smaller of the gate's (``fm - fk``) and the first, so the force that
    either the wind with the known contact or the wind alone explains is not flagged (all three
    equal where ``fk`` is zero), and whether the drag scales and the inflow gain learnt from this
    sample (1.0 or 0.0: the caller's learning window counts these samples' time).

    Cost (each sample runs this): the model's inflow at the airspeed and at the six of the
    central-difference Jacobian is solved in one lockstep pass (:func:`_est_inflow_lockstep`, the
    same numbers as seven :func:`est_model` calls), the linear algebra is written out for these
    small systems (innovation covariance formed once, its blocks reused; Cholesky, LU with partial
    pivoting where a covariance is not positive definite), and the scratch is one block, ``work``
    (:func:`wind_ekf_work_size` float64; None: allocated here), which :func:`observer_run` passes in
    (one allocation per call, not four).
    """
    n = w.shape[0]
    p = x.shape[0] - 3
    nx = 3 + p
    M = 3 + n  # force (3) and power (n) measurements
    M1 = M + 1  # and the pseudo-measurement
    C = max(M1, nx)
    # scratch, in one block (``work`` or allocated here): the lockstep inflow (6 rows of 7 n), the
    # matrices by rows of width C, and the pivots and selected rows (integers)
    if work is None:
        work = np.empty(wind_ekf_work_size(n, nx))
    L = work[0:42 * n].reshape((6, 7 * n))
    o_vv, o_f0, o_m0, o_p0, o_fp, o_fn, o_mp, o_pp, o_pn, o_y, o_rn = 0, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16
    o_jv = 17
    o_h = o_jv + M
    o_hp = o_h + M
    o_s = o_hp + M
    o_a = o_s + M
    o_hsp = o_a + M1
    o_kt = o_hsp + M1
    o_ys = o_kt + M1
    o_rs = o_ys + 1
    o_b = o_rs + 1
    o_ikh = o_b + 1
    o_t1 = o_ikh + nx
    o_w = 42 * n
    o_i = o_w + (o_t1 + nx) * C
    Wk = work[o_w:o_i].reshape((o_t1 + nx, C))
    ip = work[o_i:o_i + 2 * M1].view(np.int64)
    piv, sel = ip[0:M1], ip[M1:2 * M1]
    if p > 3:
        # the vertical wind's running mean z (time constant t_vz): z <- z + a (w_z - z)
        az = -math.expm1(-dt / t_vz)
        x[6] += az * (x[2] - x[6])
        for j in range(nx):
            Pc[6, j] = (1.0 - az) * Pc[6, j] + az * Pc[2, j]
        for i in range(nx):
            Pc[i, 6] = (1.0 - az) * Pc[i, 6] + az * Pc[i, 2]
    # with the drag learnt (9 entries): the body drag scale and the inflow gain, entries 7 and 8; they
    # learn while the vehicle manoeuvres (horizontal ground speed v_hold or more: in steady wind the
    # airspeed then changes in a known way) at an airspeed in [v_drag, v_learn], and within the
    # caller's learning window (drag_adapt); the wind is then taken as steady (its process noise
    # times qd_factor), or it would follow the force's oscillation around the manoeuvre that tells
    # the drag's shape (a random walk of q_wind follows a circle's period)
    split = p > 5
    gs2 = v_W[0] * v_W[0] + v_W[1] * v_W[1]
    va2 = 0.0
    for i in range(3):
        va2 += (v_W[i] - x[i]) * (v_W[i] - x[i])
    drag_on = (split and adapt and drag_adapt and v_drag < math.inf and gs2 >= v_hold * v_hold
               and v_drag * v_drag <= va2 <= v_learn * v_learn)
    if drag_on:
        q = q * qd_factor
    for i in range(3):
        Pc[i, i] += q * dt
    for j in range(min(p, 3)):
        Pc[3 + j, 3 + j] += qg[j] * dt
    if split:
        Pc[7, 7] += qg[2] * dt
        Pc[8, 8] += qg[2] * dt
    gT = 1.0
    gP = 1.0
    sR = 1.0
    sB = 1.0
    gL = 1.0
    if p > 0:
        gT = math.exp(x[3])
        gP = math.exp(x[4])
        sR = math.exp(x[5])
        sB = sR
    if split:
        sB = math.exp(x[7])
        gL = math.exp(x[8])
    kin = k_inflow * gL
    # the drag scales and the inflow gain are held while the vehicle hovers (horizontal ground speed
    # below v_hold): in steady wind the airspeed then does not change, and the force fixes only the
    # product of a scale and the airspeed
    hold_d = (not drag_on) if split else (p > 3 and v_drag < math.inf and gs2 < v_hold * v_hold)
    Tn = 0.0
    for i in range(n):
        Tn += kf_veh * w[i] * w[i]
    # the airspeed (body) and the six of the central differences: v ± h e_j (as v + h, then - 2h)
    VV = Wk[o_vv:o_vv + 7]
    for i in range(3):
        VV[0, i] = (R[0, i] * (v_W[0] - x[0]) + R[1, i] * (v_W[1] - x[1]) + R[2, i] * (v_W[2] - x[2]))
    h = 0.05
    for j in range(3):
        for i in range(3):
            VV[1 + 2 * j, i] = VV[0, i]
            VV[2 + 2 * j, i] = VV[0, i]
        VV[1 + 2 * j, j] += h
        VV[2 + 2 * j, j] = VV[1 + 2 * j, j] - 2 * h
    c = 1.0 / (2.0 * rho * area)
    _est_inflow_lockstep(w, VV, 7, k_f, c, kin, nit, L)
    vr = VV[0]
    f0, m0, P0 = Wk[o_f0], Wk[o_m0], Wk[o_p0]
    fp, fmn, mp, Pp, Pn = Wk[o_fp], Wk[o_fn], Wk[o_mp], Wk[o_pp], Wk[o_pn]
    dxy, cda, et = d_xy * sR, cd_area * sB, eta / gP
    _est_model_solved(w, vr, L, 0, k_f, rho, rpos, dxy, d_z, cda, et, p_idle, f0, m0, P0)
    # Jacobian of (f, P) w.r.t. v_r_B by central differences, then w.r.t. w_W: dv_r/dw = -R^T
    Jv = Wk[o_jv:o_jv + M]
    for j in range(3):
        kp, kn = 1 + 2 * j, 2 + 2 * j
        _est_model_solved(w, VV[kp], L, kp, k_f, rho, rpos, dxy, d_z, cda, et, p_idle, fp, mp, Pp)
        _est_model_solved(w, VV[kn], L, kn, k_f, rho, rpos, dxy, d_z, cda, et, p_idle, fmn, mp, Pn)
        for i in range(3):
            Jv[i, j] = (fp[i] - fmn[i]) / (2 * h)
        for i in range(n):
            Jv[3 + i, j] = (Pp[i] - Pn[i]) / (2 * h)
    H = Wk[o_h:o_h + M]
    for i in range(M):
        for j in range(nx):
            H[i, j] = 0.0
        for j in range(3):
            s = 0.0
            for k in range(3):
                s -= Jv[i, k] * R[j, k]
            H[i, j] = s * gT if i < 3 else s
    if p > 0:
        # d/d ln g_T of g_T f + (g_T - 1)(0, 0, -Tn); d/d ln g_P: the power above idle;
        # d/d ln s_R, ln s_B: the drag parts of the force (the model is linear in the drag
        # coefficients, and its inflow does not depend on them)
        for i in range(3):
            H[i, 3] = gT * f0[i]
        H[2, 3] -= gT * Tn
        for i in range(n):
            H[3 + i, 4] = P0[i] - p_idle
        drag_in = vr[0] * vr[0] + vr[1] * vr[1] + vr[2] * vr[2] >= v_drag * v_drag
        if drag_in and not split:  # one scale on both drags: the model without drag
            _est_model_solved(w, vr, L, 0, k_f, rho, rpos, 0.0, d_z, 0.0, et, p_idle, fp, mp, Pp)
            for i in range(3):
                H[i, 5] = gT * (f0[i] - fp[i])
        if drag_in and split:
            _est_model_solved(w, vr, L, 0, k_f, rho, rpos, 0.0, d_z, cda, et, p_idle, fp, mp, Pp)
            _est_model_solved(w, vr, L, 0, k_f, rho, rpos, dxy, d_z, 0.0, et, p_idle, fmn, mp, Pn)
            for i in range(3):
                H[i, 5] = gT * (f0[i] - fp[i])
                H[i, 7] = gT * (f0[i] - fmn[i])
            # d/d ln g_λ by central differences in ln k_λ (the inflow solved again at k_λ e^±hl; L is
            # not needed after this: the updated state's model solves its own)
            hl = 0.01
            _est_inflow_lockstep(w, VV, 1, k_f, c, kin * math.exp(hl), nit, L)
            _est_model_solved(w, vr, L, 0, k_f, rho, rpos, dxy, d_z, cda, et, p_idle, fp, mp, Pp)
            _est_inflow_lockstep(w, VV, 1, k_f, c, kin * math.exp(-hl), nit, L)
            _est_model_solved(w, vr, L, 0, k_f, rho, rpos, dxy, d_z, cda, et, p_idle, fmn, mp, Pn)
            for i in range(3):
                H[i, 8] = gT * (fp[i] - fmn[i]) / (2 * hl)
            for i in range(n):
                H[3 + i, 8] = (Pp[i] - Pn[i]) / (2 * hl)
    y, Rn = Wk[o_y], Wk[o_rn]
    for i in range(3):
        y[i] = fm[i] - fk[i] - gT * f0[i]
        Rn[i] = sig_f[i] ** 2 + (rel_f * abs(f0[i])) ** 2 + 1e-6
    y[2] += (gT - 1.0) * Tn
    for i in range(n):
        y[3 + i] = Pm[i] - P0[i]
        Rn[3 + i] = sig_p[i] ** 2
    # the innovation covariance of every measurement, H P Hᵀ + R, once (HP = H P)
    HP = Wk[o_hp:o_hp + M]
    _matmul_into(H, Pc, M, nx, nx, HP)
    Sa = Wk[o_s:o_s + M]
    for i in range(M):
        for j in range(i + 1):
            s = 0.0
            for k in range(nx):
                s += HP[i, k] * H[j, k]
            Sa[i, j] = s
            Sa[j, i] = s
        Sa[i, i] += Rn[i]
    A = Wk[o_a:o_a + M1]
    b = Wk[o_b]
    # force NIS (before update)
    nis_f = _spd_quad(Sa, 0, 3, y, A, piv, b)
    out[0] = nis_f
    out[13] = nis_f
    if fk[0] != 0.0 or fk[1] != 0.0 or fk[2] != 0.0:
        # the force-side contact test: neither the wind with the known contact nor the wind alone
        # (the measured force's own NIS, the known contact put back: out[0]) explains the force
        y0, y1, y2 = y[0], y[1], y[2]
        for i in range(3):
            y[i] += fk[i]
        out[0] = _spd_quad(Sa, 0, 3, y, A, piv, b)
        out[13] = min(nis_f, out[0])
        y[0], y[1], y[2] = y0, y1, y2
    if inn is not None:
        # the force innovation (the gate's) and its covariance (xx, xy, xz, yy, yz, zz): the windowed
        # onset test's sample
        inn[0], inn[1], inn[2] = y[0], y[1], y[2]
        inn[3], inn[4], inn[5] = Sa[0, 0], Sa[0, 1], Sa[0, 2]
        inn[6], inn[7], inn[8] = Sa[1, 1], Sa[1, 2], Sa[2, 2]
    # power NIS (before update); without power measurements (a log that has none) their
    # innovation covariance can be singular
    out[9] = _spd_quad(Sa, 3, n, y[3:], A, piv, b) if use_p else 0.0
    force_in = use_f and nis_f < gate_f
    v2 = vr[0] * vr[0] + vr[1] * vr[1] + vr[2] * vr[2]
    learn = p > 0 and adapt and force_in and v2 <= v_learn * v_learn
    nr = 0
    if force_in:
        for i in range(3):
            sel[nr] = i
            nr += 1
    if use_p:
        for i in range(n):
            sel[nr] = 3 + i
            nr += 1
    if learn and p > 3 and dt > 0.0:
        sel[nr] = M  # the pseudo-measurement: the vertical wind's running mean is zero
        nr += 1
    out[1] = 0.0
    if nr > 0:
        HsP, KT, ys, Rs = Wk[o_hsp:o_hsp + M1], Wk[o_kt:o_kt + M1], Wk[o_ys], Wk[o_rs]
        r_vz = sig_vz * sig_vz * t_vz / dt if dt > 0.0 else 0.0
        # S = Hs P Hsᵀ + Rs from the blocks above; Hs P (nr, nx)
        for a in range(nr):
            ra = sel[a]
            if ra < M:
                ys[a] = y[ra]
                Rs[a] = Rn[ra]
                for j in range(nx):
                    HsP[a, j] = HP[ra, j]
            else:
                ys[a] = -x[6]
                Rs[a] = r_vz
                for j in range(nx):
                    HsP[a, j] = Pc[6, j]
        # S factored by Cholesky (positive definite: no pivoting, half the work of LU); by LU with
        # partial pivoting where it is not
        _selected_cov(A, sel, nr, M, Sa, HP, Pc, Rs)
        chol = _chol(A, nr)
        if not chol:  # the factorisation overwrote A: formed again
            _selected_cov(A, sel, nr, M, Sa, HP, Pc, Rs)
            _lu_factor(A, nr, piv)
        # the gain K = P Hsᵀ S⁻¹, as Kᵀ = S⁻¹ (Hs P)
        for j in range(nx):
            for a in range(nr):
                b[a] = HsP[a, j]
            if chol:
                _chol_solve(A, nr, b)
            else:
                _lu_solve(A, nr, piv, b)
            for a in range(nr):
                KT[a, j] = b[a]
        schmidt = p > 0 and (not learn or hold_d)
        if schmidt:
            # the gains held (or, hovering, the drag scales and the inflow gain): a Schmidt update
            # (valid for any gain matrix, Joseph form)
            for j in range(3, nx):
                if learn and not (hold_d and (j == 5 or j >= 7)):
                    continue
                for a in range(nr):
                    KT[a, j] = 0.0
        for j in range(nx):
            s = 0.0
            for a in range(nr):
                s += KT[a, j] * ys[a]
            x[j] += s
        if schmidt:
            IKH, T1 = Wk[o_ikh:o_ikh + nx], Wk[o_t1:o_t1 + nx]
            for i in range(nx):
                for j in range(nx):
                    s = 1.0 if i == j else 0.0
                    for a in range(nr):
                        ra = sel[a]
                        s -= KT[a, i] * (H[ra, j] if ra < M else (1.0 if j == 6 else 0.0))
                    IKH[i, j] = s
            _matmul_into(IKH, Pc, nx, nx, nx, T1)
            for i in range(nx):
                for j in range(nx):
                    s = 0.0
                    for k in range(nx):
                        s += T1[i, k] * IKH[j, k]
                    for a in range(nr):
                        s += KT[a, i] * Rs[a] * KT[a, j]
                    Pc[i, j] = s
        else:
            # P <- (I - K Hs) P = P - K (Hs P)
            for i in range(nx):
                for j in range(nx):
                    s = 0.0
                    for a in range(nr):
                        s += KT[a, i] * HsP[a, j]
                    Pc[i, j] -= s
        for i in range(nx):
            for j in range(i):
                s = 0.5 * (Pc[i, j] + Pc[j, i])
                Pc[i, j] = s
                Pc[j, i] = s
        # the update's NIS, ysᵀ S⁻¹ ys (‖L⁻¹ ys‖² with the Cholesky factor)
        for a in range(nr):
            b[a] = ys[a]
        s = 0.0
        if chol:
            _chol_fwd(A, nr, b)
            for a in range(nr):
                s += b[a] * b[a]
        else:
            _lu_solve(A, nr, piv, b)
            for a in range(nr):
                s += ys[a] * b[a]
        out[1] = s
    out[2] = 1.0 if force_in else 0.0
    out[14] = 1.0 if (drag_on and learn) else 0.0
    if p > 0:
        for j in range(3):
            if x[3 + j] > bound[j]:
                x[3 + j] = bound[j]
            elif x[3 + j] < -bound[j]:
                x[3 + j] = -bound[j]
        gT = math.exp(x[3])
        gP = math.exp(x[4])
        sR = math.exp(x[5])
        sB = sR
    if split:
        for j in (7, 8):
            if x[j] > bound[2]:
                x[j] = bound[2]
            elif x[j] < -bound[2]:
                x[j] = -bound[2]
        sB = math.exp(x[7])
        kin = k_inflow * math.exp(x[8])
    if p > 0:
        dxy, cda, et = d_xy * sR, cd_area * sB, eta / gP
    # the model at the updated state: the wrench the estimator subtracts
    for i in range(3):
        vr[i] = (R[0, i] * (v_W[0] - x[0]) + R[1, i] * (v_W[1] - x[1]) + R[2, i] * (v_W[2] - x[2]))
    _est_inflow_lockstep(w, VV, 1, k_f, c, kin, nit, L)
    _est_model_solved(w, vr, L, 0, k_f, rho, rpos, dxy, d_z, cda, et, p_idle, f0, m0, P0)
    if wb is not None:  # the body rates: the hubs' own velocities
        _est_rotation_torque(w, wb, vr, rpos, L, c, dxy, d_z, m0)
    # the force-balance gain's correction (g_T - 1)(f + (0, 0, -Tn)), body
    c0, c1, c2 = (gT - 1.0) * f0[0], (gT - 1.0) * f0[1], (gT - 1.0) * (f0[2] - Tn)
    for i in range(3):
        out[10 + i] = R[i, 0] * c0 + R[i, 1] * c1 + R[i, 2] * c2
        out[3 + i] = R[i, 0] * f0[0] + R[i, 1] * f0[1] + R[i, 2] * f0[2] + out[10 + i]
        out[6 + i] = m0[i]


@nb.njit(cache=True)
def ident_restart(xs, Ps, x, prior):
    """The identifying filter (``xs``, ``Ps``; with ``adapt_drag``) restarted from the wind filter's
    estimate ``x`` with the prior covariance ``diag(prior)``: until the drag first learns, so that its
    steady wind starts from a converged one, not from calm air (from 0 in 9 m/s of wind, the first
    updates took the scales to their bounds)."""
    for j in range(xs.shape[0]):
        xs[j] = x[j]
        for k in range(xs.shape[0]):
            Ps[j, k] = 0.0
        Ps[j, j] = prior[j]


@nb.njit(cache=True)
def take_identified(x, P, xs, Ps):
    """The identifying filter's drag scales and inflow gain (entries 5, 7, 8 of ``xs``, ``Ps``; with
    ``adapt_drag``) into the wind filter's ``x``, ``P``: their values and variances, uncorrelated
    with the rest (the filter holds them: their uncertainty enters its innovations)."""
    for j in (5, 7, 8):
        x[j] = xs[j]
        for k in range(P.shape[1]):
            P[j, k] = 0.0
            P[k, j] = 0.0
        P[j, j] = Ps[j, j]


@nb.njit(cache=True)
def wind_prep(q, w, acc, mass, k_f, Pm, rel, abs_, model_W, R, fm, sig_p):
    """Attitude ``R`` (3, 3), instantaneous external force ``fm = m a_B - f_B`` (3,), power sigmas."""
    quat_to_rotmat_into(q, R)
    T = 0.0
    for i in range(w.shape[0]):
        T += k_f * w[i] * w[i]
        sig_p[i] = math.sqrt((rel * Pm[i]) ** 2 + abs_ * abs_ + model_W * model_W)
    fm[0] = mass * acc[0]
    fm[1] = mass * acc[1]
    fm[2] = mass * acc[2] + T


# =========================================================================== the observer, compiled
#
# :meth:`aerowrench.observer.Observer.run`: the chain of :meth:`Observer.step` (validity layer, wind
# filter, wrench estimator, domain flags, detectors) over a block of samples in one call. The Python
# ``step`` is the readable reference; tests/test_observer_compiled.py checks both agree to 1e-9.
# The layouts below are shared with :mod:`aerowrench.observer`, which builds the parameter vector
# from the observer's own fields (one configuration).

#: channel order of the validity layer (``observer.CHANNELS``), then the clock
OBS_CHANNELS = ("acc", "gyro", "omega", "pos", "vel", "att", "power")
#: the float parameters of :func:`observer_run`, in order
OBS_FPARAMS = ("max_acc", "max_acc_step", "max_gyro", "max_gyro_step", "max_speed", "max_position",
               "omega_limit", "max_power", "quat_norm_tol", "max_gap", "rearm_time", "mass", "g",
               "k_f_x", "k_f_y", "k_f_z", "k_m_x", "k_m_y", "k_m_z", "chi2_threshold", "rel2",
               "seed_threshold", "nis_gate", "power_gate", "arm_time", "sat_hi", "sat_lo",
               "model_omega_max", "airspeed_max", "veh_k_f", "power_noise_rel", "power_noise_abs",
               "power_model_W", "q_wind", "q_contact_factor", "model_rel_force", "gate_f", "aero_k_f",
               "rho", "rotor_area", "d_xy", "d_z", "cd_area", "k_inflow", "eta", "p_idle", "power_window",
               "flying_omega2", "release_floor2", "release_keep2", "reacquire_time", "sigma_p0",
               "saturation_disarms", "adapt_q", "adapt_q_drag", "adapt_bound", "adapt_bound_drag",
               "adapt_vertical_window", "adapt_vertical_sigma", "adapt_drag_airspeed",
               "adapt_max_airspeed", "release_floor_m2", "release_torque_veto2", "release_on_drop",
               "restore_wind_onset", "restore_wind_lookback",
               "release_torque_keep2", "release_torque_force_keep2", "track_during_contact",
               "q_track_factor", "contact_hold_tau", "max_stuck_acc", "max_stuck_gyro",
               "track_min_airspeed", "onset_gate", "onset_confirm", "adapt_drag_ground_speed",
               "adapt_drag_window", "adapt_drag_q_factor", "adapt_drag_noise_factor", "hub_velocities",
               *(f"ident_prior_{j}" for j in range(9)), "onset_window", "onset_window_gate",
               "release_onset_step")
#: the slot of the wind filter's drag-hold ground speed in the parameter vector
_FP_DRAG_GROUND_SPEED = OBS_FPARAMS.index("adapt_drag_ground_speed")
#: the slots of the drag's learning window and of the wind's process noise factor within it
_FP_DRAG_WINDOW = OBS_FPARAMS.index("adapt_drag_window")
_FP_DRAG_Q_FACTOR = OBS_FPARAMS.index("adapt_drag_q_factor")
#: the first of the identifying filter's nine prior variances (WindEstimator.initial_state's)
_FP_IDENT_PRIOR = OBS_FPARAMS.index("ident_prior_0")
_FP_DRAG_NOISE = OBS_FPARAMS.index("adapt_drag_noise_factor")
#: whether the model's torque includes the hub velocities of the body rates
_FP_HUB = OBS_FPARAMS.index("hub_velocities")
#: the windowed onset test's length in samples (0: off)
_FP_ONSET_WINDOW = OBS_FPARAMS.index("onset_window")
_FP_WINDOW_GATE = OBS_FPARAMS.index("onset_window_gate")
#: the longest window the state has room for (samples)
ONSET_WINDOW_MAX = 16
#: whether the release rule also tests the drop against the contact's onset step
_FP_ONSET_STEP = OBS_FPARAMS.index("release_onset_step")
#: the scalar state of :func:`observer_run` (``S``), by slot
OBS_STATE = {"f_W": 0, "m_B": 3, "mv_W": 6, "Jw_B": 9, "kf_W": 12, "km_B": 15, "started": 18,
             "nis_power_avg": 19, "wind_started": 20, "contact": 21, "t0": 22, "t_prev": 23,
             "pending": 24, "wind_pending": 25, "has_aero": 26, "aero": 27, "valid": 33,
             "rearm_until": 34, "has_prev": 35, "prev_t": 36, "prev_q": 37, "hist_len": 41, "hist_head": 42,
             "reacquire_until": 43, "aero_gain": 44, "restore_pending": 47, "c_hold_W": 48, "c_n": 51,
             "c_gated": 52, "prev_gyro": 53, "imu_raw": 56, "imu_since": 62, "imu_has": 64,
             "onset_n": 66, "drag_time": 67, "inn_n": 68, "inn_head": 69, "inn": 70,
             "on_pre": 70 + 9 * ONSET_WINDOW_MAX, "on_step": 76 + 9 * ONSET_WINDOW_MAX,
             "on_state": 82 + 9 * ONSET_WINDOW_MAX}
OBS_STATE_SIZE = 83 + 9 * ONSET_WINDOW_MAX
#: the slots of the release rule's onset step (release_onset_step): the external wrench (f_ext_W,
#: m_ext_B) of the last sample before a flag rose, its step to the end of the flag's first window,
#: and whether that step is held (1) or not yet (0)
_S_ON_PRE, _S_ON_STEP, _S_ON_STATE = OBS_STATE["on_pre"], OBS_STATE["on_step"], OBS_STATE["on_state"]
#: slots of the onset confirmation (``onset_confirm``): its lower level and count in ``fp``, its run in ``S``
OBS_ONSET_GATE = OBS_FPARAMS.index("onset_gate")
_S_ONSET_N = OBS_STATE["onset_n"]
#: the slot of the drag's learning time (s of samples it learnt from)
_S_DRAG_TIME = OBS_STATE["drag_time"]
#: the slots of the windowed onset test: its samples held, the oldest's row, the rows (9 each)
_S_INN_N, _S_INN_HEAD, _S_INN = OBS_STATE["inn_n"], OBS_STATE["inn_head"], OBS_STATE["inn"]
#: the output columns of :func:`observer_run` (``out``, one row per sample), by slot
OBS_OUT = {"f_ext_W": 0, "m_ext_B": 3, "wind_W": 6, "f_aero_W": 9, "m_aero_B": 12, "f_contact_W": 15,
           "m_contact_B": 18, "valid": 21, "coasting": 22, "contact": 23, "seed_stat": 24, "seed_flag": 25,
           "chi2_stat": 26, "chi2_flag": 27, "nis_stat": 28, "nis_flag": 29, "power_stat": 30,
           "power_flag": 31, "saturated": 32, "model_valid": 33, "f_contact_B": 34, "dt": 37,
           "model_scale": 38, "drag_learnt": 43, "model_scale_std": 44, "window_stat": 49, "window_flag": 50}
OBS_OUT_SIZE = 51


@nb.njit(cache=True)
def _obs_check(ch, v, t, last_has, last_t, last_val, fp):
    """One channel of ``observer.check_measurement`` (same rules, same limits): usable or not."""
    if ch == 2 or ch == 6:  # omega, power: every entry in range (NaN fails)
        top = fp[6] if ch == 2 else fp[7]
        bottom = 0.0 if ch == 2 else -fp[7]
        for i in range(v.shape[0]):
            if not (bottom <= v[i] <= top):
                return False
        return True
    s2 = 0.0
    for i in range(v.shape[0]):
        s2 += v[i] * v[i]
    if ch == 0 or ch == 1:
        lim = fp[0] if ch == 0 else fp[2]
        step = fp[1] if ch == 0 else fp[3]
        good = s2 <= lim * lim
        if good and last_has[ch] and t - last_t[ch] <= fp[9]:
            d2 = 0.0
            for i in range(3):
                d = v[i] - last_val[ch, i]
                d2 += d * d
            good = d2 <= step * step
        return good
    if ch == 3:
        return s2 <= fp[5] * fp[5]
    if ch == 4:
        return s2 <= fp[4] * fp[4]
    if s2 == s2:
        return abs(math.sqrt(s2) - 1.0) <= fp[8]
    return False


@nb.njit(cache=True, inline="always")
def _obs_forget_known(S):
    """The contact the wind filter took as known (``track_during_contact``) is forgotten."""
    for i in range(48, 53):
        S[i] = 0.0


@nb.njit(cache=True, inline="always")
def _obs_flagged_rows(HIST):
    """How many of the release window's rows (``HIST``) had the flag up."""
    m = 0
    for j in range(HIST.shape[0]):
        if HIST[j, 6] > 0.5:
            m += 1
    return m


@nb.njit(cache=True, inline="always")
def _obs_contact_ended(S, WP, t, fp):
    """A flagged contact has ended (released, or its flag dropped): the contact estimate restarts
    from zero and the wind filter re-acquires from the force for ``reacquire_time`` (the wind's
    uncertainty reset to ``sigma_p0``; the learnt model's kept; a contact the wind filter took as
    known is forgotten)."""
    S[43] = t + fp[50]
    S[_S_ON_STATE] = 0.0  # (the onset step goes with the contact)
    _obs_forget_known(S)
    for i in range(6):
        S[i] = 0.0
    for i in range(3):
        for j in range(WP.shape[1]):
            WP[i, j] = 0.0
            WP[j, i] = 0.0
        WP[i, i] = fp[51] * fp[51]


@nb.njit(cache=True)
def observer_run(T, DT, ACC, GYR, OM, POS, VEL, Q, PW, has_pw, kind, wind_mode, method, power_test,
                 needs, needs_all, fp, J, A, info, var0, sig_f, rpos, nit, S, WX, WP,
                 last_has, last_t, last_val, HIST, counts, out):
    """:meth:`aerowrench.observer.Observer.step` over ``N`` samples, the state carried in place.

    Inputs (sample ``k``): time ``T`` (N,) s and step ``DT`` (N,) s, ``ACC``, ``GYR``, ``POS``, ``VEL``
    (N, 3) (m/s², rad/s, m, m/s), ``OM`` (N, n) rad/s, ``Q`` (N, 4) (w, x, y, z), ``PW`` (N, n) W
    (read only when ``has_pw``). ``kind``: 0 momentum, 1 acceleration, 2 hybrid; ``wind_mode``: the
    wind filter runs (``method`` 0 power, 1 force, 2 fusion); ``needs`` / ``needs_all`` (7,) bool:
    the channels (:data:`OBS_CHANNELS`) the wrench estimator / any stage reads; ``fp``: the
    :data:`OBS_FPARAMS`; ``J`` (3, 3) inertia, ``A`` (4, n) allocation matrix, ``info`` (6, 6) the
    chi-square detector's inverse covariance, ``var0`` (6,) the wind-mode remainder variances,
    ``sig_f`` (3,) the wind filter's force sigmas, ``rpos`` (n, 3) the aerodynamic model's rotor
    positions, ``nit`` its inflow iterations.

    State (updated in place): ``S`` (:data:`OBS_STATE`), the wind filter's state ``WX`` (3,) (the
    wind), (7,) (with online adaptation: the wind, the model's log-gains and the vertical wind's mean,
    :func:`wind_ekf_step`) and its covariance ``WP`` (3, 3) or (7, 7); learning the drag
    (``adapt_drag``), ``WX`` (18,) and ``WP`` (18, 9): the wind filter's nine entries (with the body
    drag scale and the inflow gain) and their covariance, then the identifying filter's (the
    drag learnt with the wind nearly steady, :meth:`aerowrench.estimation.wind.WindEstimator.step`;
    its time learnt in ``S``), last accepted sample per channel ``last_has``
    (7,), ``last_t`` (7,), ``last_val`` (7, max(4, n)), the release rule's ring of the last ``M``
    samples' ``(f_ext_W, f_contact_W, previous flag, m_ext_B, m_contact_B, saturated, wind_W)``
    ``HIST`` (M, 17) (wind mode), ``counts`` (12,)
    int: dropped per channel and clock, coasted, invalid, saturated, model-invalid samples. Output:
    ``out`` (:data:`OBS_OUT_SIZE`, N) (:data:`OBS_OUT`), one contiguous row per quantity.
    """
    N = T.shape[0]
    n = OM.shape[1]
    mass, g, max_gap = fp[11], fp[12], fp[9]
    # the scratch in two allocations (a closed loop calls this once per sample)
    flags = np.zeros(14, dtype=np.bool_)
    ok = flags[0:7]
    present = flags[7:14]
    present[:] = True
    present[6] = has_pw
    # with adapt_drag, WX (18,) and WP (18, 9) carry the identifying filter's state after the wind
    # filter's (rows 9-17): its drag scales and inflow gain learnt with the wind taken as steady
    nxm = WP.shape[1]
    ident = WX.shape[0] > nxm
    WXm, WPm = WX[:nxm], WP[:nxm]
    WXs, WPs = WX[nxm:], WP[nxm:]
    nw = wind_ekf_work_size(n, nxm)
    buf = np.empty(91 + 3 * n + nw)
    wout_s = buf[64 + 3 * n + nw:79 + 3 * n + nw]  # the identifying filter's outputs
    zeros3 = buf[79 + 3 * n + nw:82 + 3 * n + nw]  # its known contact (none); the rates, hubs off
    winn = buf[82 + 3 * n + nw:91 + 3 * n + nw]  # the force innovation of the windowed onset test
    m_win = int(fp[_FP_ONSET_WINDOW])
    ring = S[_S_INN:_S_INN + 9 * ONSET_WINDOW_MAX].reshape((ONSET_WINDOW_MAX, 9))
    zeros3[:] = 0.0
    sig_fs = np.empty(3)  # and its measurement noise (its wind steady: the model's error is correlated)
    sig_ps = np.empty(n)
    for i in range(3):
        sig_fs[i] = sig_f[i] * fp[_FP_DRAG_NOISE]
    prior = fp[_FP_IDENT_PRIOR:_FP_IDENT_PRIOR + 9]  # the identifying filter's prior variances
    h_acc = buf[0:3]
    h_gyr = buf[3:6]
    h_vel = buf[6:9]
    h_q = buf[9:13]
    R = buf[13:22].reshape((3, 3))
    fm = buf[22:25]
    wout = buf[25:40]
    e = buf[40:46]
    a_prev = buf[46:52]
    # online adaptation: the wind filter's state carries the model's log-gains or not (3,)
    qg = buf[52:55]
    gbound = buf[55:58]
    fmW = buf[58:61]  # the measured external force, world (the wind tracked during contact)
    fk = buf[61:64]  # the contact taken as known, body (the wind tracked during contact)
    n_rel = HIST.shape[0] - 1  # the release window (2/K), in samples
    qg[0], qg[1], qg[2] = fp[53], fp[53], fp[54]
    gbound[0], gbound[1], gbound[2] = fp[55], fp[55], fp[56]
    h_om = buf[64:64 + n]
    h_pw = buf[64 + n:64 + 2 * n]
    sig_p = buf[64 + 2 * n:64 + 3 * n]
    wwork = buf[64 + 3 * n:64 + 3 * n + nw]  # the wind filter's scratch
    h_pw[:] = 0.0
    wout[:] = 0.0
    a_prev[:] = 0.0
    for k in range(N):
        t = T[k]
        dt = DT[k]
        t_raw = t
        has_tprev = S[23] == S[23]
        time_ok = math.isfinite(t) and math.isfinite(dt) and dt > 0 and (not has_tprev or t > S[23])
        # 0. validity
        if not time_ok:
            counts[7] += 1
            for c in range(7):
                ok[c] = False
            t = S[23] if has_tprev else 0.0
            dt = 0.0
        else:
            ok[0] = _obs_check(0, ACC[k], t, last_has, last_t, last_val, fp)
            ok[1] = _obs_check(1, GYR[k], t, last_has, last_t, last_val, fp)
            ok[2] = _obs_check(2, OM[k], t, last_has, last_t, last_val, fp)
            ok[3] = _obs_check(3, POS[k], t, last_has, last_t, last_val, fp)
            ok[4] = _obs_check(4, VEL[k], t, last_has, last_t, last_val, fp)
            ok[5] = _obs_check(5, Q[k], t, last_has, last_t, last_val, fp)
            ok[6] = _obs_check(6, PW[k], t, last_has, last_t, last_val, fp) if has_pw else False
            for c in range(2):
                # the stuck-sensor test: the accelerometer / gyro reading exactly the same, every axis,
                # for longer than its limit (inf: off)
                lim = fp[71 + c]
                if lim < math.inf:
                    v = ACC[k] if c == 0 else GYR[k]
                    same = S[64 + c] > 0.5
                    for i in range(3):
                        if not v[i] == S[56 + 3 * c + i]:  # NaN never equals
                            same = False
                    if not same:
                        S[62 + c] = t
                        S[64 + c] = 1.0
                        for i in range(3):
                            S[56 + 3 * c + i] = v[i]
                    elif t - S[62 + c] > lim + 1e-9:
                        ok[c] = False
        all_ok = True
        for c in range(7):
            if not present[c]:
                continue
            if ok[c]:
                if c == 0:
                    v = ACC[k]
                elif c == 1:
                    v = GYR[k]
                elif c == 2:
                    v = OM[k]
                elif c == 3:
                    v = POS[k]
                elif c == 4:
                    v = VEL[k]
                elif c == 5:
                    v = Q[k]
                else:
                    v = PW[k]
                last_has[c] = True
                last_t[c] = t
                for i in range(v.shape[0]):
                    last_val[c, i] = v[i]
            else:
                all_ok = False
                if time_ok:
                    counts[c] += 1
        # the held sample: rejected channels replaced by their last accepted value
        held = True
        for c in (0, 1, 2, 4, 5):
            if not ok[c] and not last_has[c] and needs_all[c]:
                held = False
        held_pw = False
        if held:
            for i in range(3):
                h_acc[i] = ACC[k, i] if (ok[0] or not last_has[0]) else last_val[0, i]
                h_gyr[i] = GYR[k, i] if (ok[1] or not last_has[1]) else last_val[1, i]
                h_vel[i] = VEL[k, i] if (ok[4] or not last_has[4]) else last_val[4, i]
            for i in range(4):
                h_q[i] = Q[k, i] if (ok[5] or not last_has[5]) else last_val[5, i]
            for i in range(n):
                h_om[i] = OM[k, i] if (ok[2] or not last_has[2]) else last_val[2, i]
            if has_pw and (ok[6] or last_has[6]):
                held_pw = True
                for i in range(n):
                    h_pw[i] = PW[k, i] if ok[6] else last_val[6, i]
            if present[1] and not ok[1] and ok[5] and S[35] > 0.5 and 0.0 < t_raw - S[36] <= fp[9]:
                # the body rates from the attitude's change: log(q_prev* ⊗ q) / dt, the shorter way
                dq_t = t_raw - S[36]
                a0, a1, a2, a3 = S[37], -S[38], -S[39], -S[40]
                b0, b1, b2, b3 = Q[k, 0], Q[k, 1], Q[k, 2], Q[k, 3]
                d0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
                d1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
                d2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
                d3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
                if d0 < 0.0:
                    d0, d1, d2, d3 = -d0, -d1, -d2, -d3
                sv = math.sqrt(d1 * d1 + d2 * d2 + d3 * d3)
                kk = 2.0 * math.atan2(sv, d0) / sv if sv > 1e-12 else 2.0
                h_gyr[0], h_gyr[1], h_gyr[2] = kk * d1 / dq_t, kk * d2 / dq_t, kk * d3 / dq_t
            if not all_ok and not ok[5] and S[35] > 0.5 and last_has[1]:
                # the attitude coasts on the gyro: q <- q_prev ⊗ exp(w dt)
                dq_t = t_raw - S[36]
                if 0.0 < dq_t <= 1.0:
                    p0, p1, p2 = h_gyr[0] * dq_t, h_gyr[1] * dq_t, h_gyr[2] * dq_t
                    ang = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
                    half = 0.5 * ang
                    kk = math.sin(half) / ang if ang > 1e-12 else 0.5
                    e0, e1, e2, e3 = math.cos(half), kk * p0, kk * p1, kk * p2
                    a0, a1, a2, a3 = S[37], S[38], S[39], S[40]
                    q0 = a0 * e0 - a1 * e1 - a2 * e2 - a3 * e3
                    q1 = a0 * e1 + a1 * e0 + a2 * e3 - a3 * e2
                    q2 = a0 * e2 - a1 * e3 + a2 * e0 + a3 * e1
                    q3 = a0 * e3 + a1 * e2 - a2 * e1 + a3 * e0
                    nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
                    h_q[0], h_q[1], h_q[2], h_q[3] = q0 / nq, q1 / nq, q2 / nq, q3 / nq
        if S[22] != S[22]:
            S[22] = t
        t0 = S[22]
        # the sample's domain: rotors at a limit, the models outside their range (airspeed from the
        # wind estimated so far)
        hi = 0.0
        lo = 0.0
        om2 = 0.0
        # the rotors' collective thrust and torques (allocation A on ϖ²), for the estimator and the
        # detectors (zero without a held sample)
        tm0 = 0.0
        tm1 = 0.0
        tm2 = 0.0
        tm3 = 0.0
        if held:
            hi = abs(h_om[0])
            lo = hi
            for i in range(n):
                a = abs(h_om[i])
                om2 += a * a
                if a > hi:
                    hi = a
                if a < lo:
                    lo = a
                w2 = h_om[i] * h_om[i]
                tm0 += w2 * A[0, i]
                tm1 += w2 * A[1, i]
                tm2 += w2 * A[2, i]
                tm3 += w2 * A[3, i]
        # a rotor at its lowest speed is an allocation at its limit only in flight
        saturated = hi >= fp[25] or (lo <= fp[26] and om2 >= fp[47])
        rotors_in_model = hi <= fp[27]
        model_valid = rotors_in_model
        if model_valid and wind_mode and held:
            vr2 = 0.0
            for i in range(3):
                d = h_vel[i] - WX[i]
                vr2 += d * d
            model_valid = vr2 <= fp[28] * fp[28]
        unsaturated = not (saturated and fp[52] > 0.5)  # (where saturation disarms)
        in_domain = model_valid and unsaturated
        # 1. wind and the model's aerodynamic wrench
        nis_f = 0.0
        nis_p = 0.0
        onset_n = 0.0
        win_fired = False  # the windowed onset test above its gate
        win_stat = 0.0  # its statistic (0 where it did not run)
        win_ok = False
        S[25] += dt
        reacquiring = t < S[43]
        if wind_mode:
            contact = S[21] > 0.5 and not reacquiring  # the flag gates the wind filter's force
            if not contact:
                _obs_forget_known(S)
            # start-up and re-acquisition: every force sample is used, none gated out
            converging = t - t0 < fp[24] or reacquiring
            if held and ok[2] and ok[4] and ok[5]:
                # outside the domain the force says nothing of the air; converging, the estimated
                # airspeed says nothing yet (beyond the range it would keep the force out for good)
                use_force = ok[0] and (in_domain or (converging and rotors_in_model and unsaturated))
                # a rotor beyond the model's speeds: its power says nothing either
                use_power = (ok[6] if has_pw else True) and rotors_in_model
                # the wind tracked during contact: past the flag's first window the contact is a
                # known force c (S[48:51], world), the mean remainder over that window, then following it
                track = fp[68] > 0.5 and contact and use_force
                if track:  # from track_min_airspeed on (the estimated airspeed)
                    va2 = 0.0
                    for i in range(3):
                        d = h_vel[i] - WX[i]
                        va2 += d * d
                    track = va2 >= fp[73] * fp[73]
                known = track and S[51] >= n_rel
                gate = math.inf if converging else fp[36]
                # onset confirmation: above the lower level, held out; also while the contact is known
                # (its end is a step of the measured force the tracked wind must not learn)
                if not converging:
                    gate = min(gate, fp[OBS_ONSET_GATE])
                wdt = S[25]
                use_p = use_power and method != 1 and held_pw
                use_f = use_force and method != 0 and (known or not contact)
                if not held_pw:
                    for i in range(n):
                        h_pw[i] = 0.0
                wind_prep(h_q, h_om, h_acc, mass, fp[29], h_pw, fp[30], fp[31], fp[32], R, fm, sig_p)
                if track:
                    for i in range(3):
                        fmW[i] = R[i, 0] * fm[0] + R[i, 1] * fm[1] + R[i, 2] * fm[2]
                for i in range(3):
                    fk[i] = R[0, i] * S[48] + R[1, i] * S[49] + R[2, i] * S[50] if known else 0.0
                # held during contact, also while tracking where the last force was gated out (the
                # contact may have ended or changed)
                qw = fp[33] * (fp[34] if contact and (S[52] > 0.5 or not known) else fp[69] if known else 1.0)
                # the wind converges first; nothing is learnt at a rotor limit nor within arm_time of a
                # release (the manoeuvre that follows a contact), nor while a contact is taken as known
                learn = (t - t0 >= fp[24] and t >= S[43] + fp[24] and not saturated and not known)
                for i in range(6):
                    a_prev[i] = S[27 + i]
                if ident and S[_S_DRAG_TIME] + 0.5 * wdt < fp[_FP_DRAG_WINDOW]:  # (the nearest sample)
                    # the identifying filter (WindEstimator.step): no contact known, no gate
                    if S[_S_DRAG_TIME] == 0.0:
                        ident_restart(WXs, WPs, WXm, prior)
                    use_f_s = use_f and not contact
                    for i in range(n):
                        sig_ps[i] = sig_p[i] * fp[_FP_DRAG_NOISE]
                    rel_s = fp[35] * fp[_FP_DRAG_NOISE]
                    wind_ekf_step(WXs, WPs, fp[33], wdt, R, h_vel, h_om, h_pw, use_p, fm, zeros3,
                                  use_f_s, sig_ps, sig_fs, rel_s, math.inf, fp[37], fp[38], fp[39], rpos,
                                  fp[40], fp[41], fp[42], fp[43], fp[44], fp[45], nit, fp[29],
                                  qg, gbound, learn, fp[57], fp[58], fp[59], fp[60], wout_s, wwork,
                                  fp[_FP_DRAG_GROUND_SPEED], fp[_FP_DRAG_Q_FACTOR], True)
                    if wout_s[14] > 0.5:
                        S[_S_DRAG_TIME] += wdt
                    take_identified(WXm, WPm, WXs, WPs)
                wb = h_gyr if fp[_FP_HUB] > 0.5 else zeros3  # the body rates
                wind_ekf_step(WXm, WPm, qw, wdt, R, h_vel, h_om, h_pw, use_p, fm, fk, use_f, sig_p, sig_f,
                              fp[35], gate, fp[37], fp[38], fp[39], rpos, fp[40], fp[41], fp[42], fp[43],
                              fp[44], fp[45], nit, fp[29], qg, gbound, learn, fp[57], fp[58], fp[59],
                              fp[60], wout, wwork, fp[_FP_DRAG_GROUND_SPEED], 1.0, False, wb, winn)
                if m_win > 0 and use_force and not converging and not contact:
                    # the windowed onset test: this sample's innovation into the last m_win (the
                    # window restarts wherever a sample is not tested: a flag up, start-up, no force)
                    win_ok = True
                    row, nn, hd = _ring_slot(int(S[_S_INN_N]), int(S[_S_INN_HEAD]), m_win)
                    for i in range(9):
                        ring[row, i] = winn[i]
                    S[_S_INN_N] = nn
                    S[_S_INN_HEAD] = hd
                    if nn == m_win:
                        win_stat = window_nis(ring[:m_win], nn, hd)
                    win_fired = win_stat > fp[_FP_WINDOW_GATE]
                if use_p:
                    S[19] += -math.expm1(-wdt / fp[46]) * (wout[9] - S[19])
                S[52] = 1.0 if (known and wout[2] < 0.5) else 0.0
                if track:
                    S[51] += 1.0
                    a = 1.0 / S[51] if S[51] <= n_rel else -math.expm1(-wdt / fp[70])
                    for i in range(3):
                        S[48 + i] += a * (fmW[i] - wout[3 + i] - S[48 + i])
                S[20] = 1.0
                for i in range(6):
                    S[27 + i] = wout[3 + i]
                for i in range(3):
                    S[44 + i] = wout[10 + i]
                if S[47] > 0.5 and S[26] > 0.5:
                    # the wind was restored at the flag's rise: the contact estimate (and the known
                    # terms it was integrated against) follow the model's change, the external
                    # wrench (the momentum's) stays
                    for i in range(6):
                        dl = wout[3 + i] - a_prev[i]
                        S[i] -= dl
                        S[12 + i] += dl
                    S[47] = 0.0
                S[26] = 1.0
                nis_f = wout[13]  # the detector's: the measured force, any known contact in it
                nis_p = S[19]
                # onset confirmation: the samples in a row above the lower level, from a sample with no
                # contact flagged (a run that has confirmed goes on through the contact it raised)
                # (against the wind alone, wout[0]: a confirmed contact, once known, is still one)
                if ((not contact or S[_S_ONSET_N] >= fp[OBS_ONSET_GATE + 1]) and use_force and not converging
                        and wout[0] > fp[OBS_ONSET_GATE]):
                    onset_n = S[_S_ONSET_N] + 1.0
                if win_fired and onset_n < fp[OBS_ONSET_GATE + 1]:
                    # the windowed test fired: an onset run that has confirmed
                    onset_n = fp[OBS_ONSET_GATE + 1]
                S[25] = 0.0
            elif S[26] < 0.5:
                for i in range(6):
                    S[27 + i] = 0.0
                for i in range(3):
                    S[44 + i] = 0.0
                S[26] = 1.0
        S[_S_ONSET_N] = onset_n
        if not win_ok:
            S[_S_INN_N] = 0.0
            S[_S_INN_HEAD] = 0.0
        has_aero = S[26] > 0.5
        # 2. the external wrench
        S[24] += dt
        coasting = not held
        for c in range(7):
            if needs[c] and not ok[c]:
                coasting = True
        if not coasting:
            span = S[24]
            if S[24] > max_gap:
                S[18] = 0.0
                span = dt
            started = S[18] > 0.5
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotmat9(h_q[0], h_q[1], h_q[2], h_q[3])
            fBz = -tm0
            wx, wy, wz = h_gyr[0], h_gyr[1], h_gyr[2]
            Jw0 = wx * J[0, 0] + wy * J[0, 1] + wz * J[0, 2]
            Jw1 = wx * J[1, 0] + wy * J[1, 1] + wz * J[1, 2]
            Jw2 = wx * J[2, 0] + wy * J[2, 1] + wz * J[2, 2]
            kf0 = r02 * fBz
            kf1 = r12 * fBz
            kf2 = r22 * fBz + mass * g
            km0 = tm1 - (wy * Jw2 - wz * Jw1)
            km1 = tm2 - (wz * Jw0 - wx * Jw2)
            km2 = tm3 - (wx * Jw1 - wy * Jw0)
            fa0 = fa1 = fa2 = 0.0
            if has_aero:
                fa0, fa1, fa2 = S[27], S[28], S[29]
                kf0 += fa0
                kf1 += fa1
                kf2 += fa2
                km0 += S[30]
                km1 += S[31]
                km2 += S[32]
            kf = (kf0, kf1, kf2)
            km = (km0, km1, km2)
            Jw = (Jw0, Jw1, Jw2)
            if kind == 0:
                if started:
                    for i in range(3):
                        mv = mass * h_vel[i]
                        u = (mv - S[6 + i]) / span - 0.5 * (kf[i] + S[12 + i])
                        a_f = -math.expm1(-fp[13 + i] * span)
                        S[i] += a_f * (u - S[i])
            else:
                b0 = mass * h_acc[0]
                b1 = mass * h_acc[1]
                b2 = mass * h_acc[2] - fBz
                fa = (fa0, fa1, fa2)
                u3 = (r00 * b0 + r01 * b1 + r02 * b2, r10 * b0 + r11 * b1 + r12 * b2,
                      r20 * b0 + r21 * b1 + r22 * b2)
                for i in range(3):
                    u = u3[i] - fa[i]
                    a_f = -math.expm1(-fp[13 + i] * span)
                    S[i] += a_f * (u - S[i])
            if started:
                for i in range(3):
                    if kind == 1:
                        u = (Jw[i] - S[9 + i]) / span - km[i]
                    else:
                        u = (Jw[i] - S[9 + i]) / span - 0.5 * (km[i] + S[15 + i])
                    a_m = -math.expm1(-fp[16 + i] * span)
                    S[3 + i] += a_m * (u - S[3 + i])
            for i in range(3):
                S[6 + i] = mass * h_vel[i]
                S[9 + i] = Jw[i]
                S[12 + i] = kf[i]
                S[15 + i] = km[i]
            S[18] = 1.0
            S[24] = 0.0
        # 3. detectors on the remainder, never on a coasted or invalid estimate
        valid = True
        for c in range(7):
            if needs_all[c] and not (last_has[c] and t - last_t[c] <= max_gap):
                valid = False
        # what the estimator integrated while invalid or outside the domain decays over 2/K
        usable = valid and in_domain
        if usable and not S[33] > 0.5:
            S[34] = t + fp[10]
        if wind_mode:
            # the release rule: over the last 2/K the external force dropped by release_fraction
            # of the contact force estimated then -> the contact has ended, the wind re-acquires
            M = HIST.shape[0]
            idx, hlen, head = _ring_slot(int(S[41]), int(S[42]), M)
            for i in range(3):
                HIST[idx, i] = S[i] + S[27 + i] if has_aero else S[i]
                HIST[idx, 3 + i] = S[i]
                HIST[idx, 7 + i] = S[3 + i] + S[30 + i] if has_aero else S[3 + i]
                HIST[idx, 10 + i] = S[3 + i]
            HIST[idx, 6] = S[21]
            HIST[idx, 13] = 1.0 if saturated else 0.0
            for i in range(3):
                HIST[idx, 14 + i] = WX[i]
            S[41], S[42] = hlen, head
            on_step = fp[_FP_ONSET_STEP] > 0.5
            if on_step and S[21] < 0.5:
                # no flag yet: this sample's external wrench (its HIST row) is the last before a rise
                for i in range(3):
                    S[_S_ON_PRE + i] = HIST[idx, i]
                    S[_S_ON_PRE + 3 + i] = HIST[idx, 7 + i]
                S[_S_ON_STATE] = 0.0
            # flagged throughout the window (its M samples), not a flicker
            if S[21] > 0.5 and hlen > M - 1 and _obs_flagged_rows(HIST) == M:
                if on_step and S[_S_ON_STATE] < 0.5:
                    # the flag's first window has passed: the external wrench's step since before it rose
                    for i in range(3):
                        S[_S_ON_STEP + i] = HIST[idx, i] - S[_S_ON_PRE + i]
                        S[_S_ON_STEP + 3 + i] = HIST[idx, 7 + i] - S[_S_ON_PRE + 3 + i]
                    S[_S_ON_STATE] = 1.0
                c2 = 0.0
                d2 = 0.0
                c2h = 0.0
                d2h = 0.0
                cm2 = 0.0
                dm2 = 0.0
                for i in range(3):
                    ci = HIST[head, 3 + i]
                    fe = S[i] + S[27 + i] if has_aero else S[i]
                    d = fe - HIST[head, i] + ci
                    c2 += ci * ci
                    d2 += d * d
                    if i < 2:
                        c2h += ci * ci
                        d2h += d * d
                    cm = HIST[head, 10 + i]
                    me = S[3 + i] + S[30 + i] if has_aero else S[3 + i]
                    d = me - HIST[head, 7 + i] + cm
                    cm2 += cm * cm
                    dm2 += d * d
                # the external force dropped so, or the contact estimate itself did (what the model
                # explains of the manoeuvre after a contact is not taken for the contact)
                n2 = 0.0
                for i in range(3):
                    n2 += S[i] * S[i]
                release = c2 > fp[48] and (d2 <= fp[49] * c2 or n2 <= fp[49] * c2)
                if not release and on_step and S[_S_ON_STATE] > 0.5:
                    # or the external force and torque both undid the steps they rose with (the
                    # contact estimate may have drifted from the contact: the wind held while it
                    # changed; a gust undoes a force step, not its torque)
                    s2 = 0.0
                    ds2 = 0.0
                    sm2 = 0.0
                    dsm2 = 0.0
                    for i in range(3):
                        si = S[_S_ON_STEP + i]
                        d = HIST[idx, i] - HIST[head, i] + si
                        s2 += si * si
                        ds2 += d * d
                        si = S[_S_ON_STEP + 3 + i]
                        d = HIST[idx, 7 + i] - HIST[head, 7 + i] + si
                        sm2 += si * si
                        dsm2 += d * d
                    release = (s2 > fp[48] and ds2 <= fp[49] * s2 and sm2 > fp[62]
                               and dsm2 <= fp[49] * sm2)
                if release and cm2 > fp[62] and dm2 > fp[49] * cm2:
                    # but not while the contact's torque, clear of the model's error, stays: a gust
                    # moved the force
                    release = False
                if not release:
                    # a vertical gust may hide the force's drop: then the horizontal force and the
                    # torque both dropped; or the contact's torque, clear of the model's error,
                    # dropped by release_torque_drop and the contact estimate fell to
                    # release_torque_force_keep of the contact's (a gust keeps the force from the
                    # full drop). Either with no rotor at a limit over the window's later half (its
                    # transients move the torque estimate while a contact lasts; a contact that
                    # saturates a rotor does so until it ends, so the earlier half may be at a limit)
                    gust_hid = c2h > fp[48] and d2h <= fp[49] * c2h and cm2 > fp[61] and dm2 <= fp[49] * cm2
                    # (the torque's drop on the external torque, or on the contact torque estimate
                    # itself: the model's torque moves with the rotor speeds as a saturation ends)
                    nm2 = S[3] * S[3] + S[4] * S[4] + S[5] * S[5]
                    torque_led = (c2 > fp[48] and n2 <= fp[67] * c2 and cm2 > fp[62]
                                  and (dm2 <= fp[66] * cm2 or nm2 <= fp[66] * cm2))
                    if gust_hid or torque_led:
                        release = True
                        for j in range(M - M // 2, M):  # the window's later half
                            if HIST[(head + j) % M, 13] > 0.5:
                                release = False
                                break
                if release:
                    _obs_contact_ended(S, WP, t, fp)
        armed = ((not has_aero or t - t0 >= fp[24]) and usable and not coasting and t >= S[34]
                 and t >= S[43])
        for i in range(3):
            e[i] = S[i]
            e[3 + i] = S[3 + i]
        if not wind_mode:
            d0, d1, d2_ = tm1 - S[3], tm2 - S[4], tm3 - S[5]
            s_stat = math.sqrt(d0 * d0 + d1 * d1 + d2_ * d2_)
            d2 = 0.0
            for i in range(6):
                acc_i = 0.0
                for j in range(6):
                    acc_i += info[i, j] * e[j]
                d2 += e[i] * acc_i
            c_flag = armed and d2 > fp[19]
            n_flag = False
            p_flag = False
            fused = c_flag
        else:
            s_stat = math.sqrt(S[3] * S[3] + S[4] * S[4] + S[5] * S[5])
            d2 = 0.0
            for i in range(6):
                # the relative model error applies to the aerodynamic part (not the gain's correction)
                am = S[27 + i] - S[44 + i] if i < 3 else S[27 + i]
                d2 += e[i] * e[i] / (var0[i] + fp[20] * am * am)
            c_flag = armed and d2 > fp[19]
            n_flag = armed and (nis_f > fp[22] or 0.0 < fp[OBS_ONSET_GATE + 1] <= onset_n
                                or win_fired)
            p_flag = armed and power_test and nis_p > fp[23]
            fused = c_flag or n_flag or p_flag
        for i in range(3):
            out[15 + i, k] = S[i]
            out[18 + i, k] = S[3 + i]
            if has_aero:
                out[i, k] = S[i] + S[27 + i]
                out[3 + i, k] = S[3 + i] + S[30 + i]
                out[9 + i, k] = S[27 + i]
                out[12 + i, k] = S[30 + i]
            else:
                out[i, k] = S[i]
                out[3 + i, k] = S[3 + i]
                out[9 + i, k] = 0.0
                out[12 + i, k] = 0.0
            out[6 + i, k] = WX[i]
        out[21, k] = valid
        out[22, k] = coasting
        out[23, k] = fused
        out[24, k] = s_stat
        out[25, k] = armed and s_stat > fp[21]
        out[26, k] = d2
        out[27, k] = c_flag
        out[28, k] = nis_f
        out[29, k] = n_flag
        out[30, k] = nis_p
        out[31, k] = p_flag
        out[32, k] = saturated
        out[33, k] = model_valid
        out[49, k] = win_stat
        out[50, k] = armed and win_fired
        # the contact part in the body frame (for the localisation pass)
        if held:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotmat9(h_q[0], h_q[1], h_q[2], h_q[3])
        else:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        out[34, k] = r00 * S[0] + r10 * S[1] + r20 * S[2]
        out[35, k] = r01 * S[0] + r11 * S[1] + r21 * S[2]
        out[36, k] = r02 * S[0] + r12 * S[1] + r22 * S[2]
        out[37, k] = dt
        # the model's learnt terms (online adaptation): g_T, g_P, s_R, s_B, g_λ (1 where not learnt)
        # and the 1-sigma of their logarithms (0 where not learnt)
        for i in range(5):
            out[38 + i, k] = 1.0
            out[44 + i, k] = 0.0
        if nxm >= 7:
            for i in range(3):
                out[38 + i, k] = math.exp(WXm[3 + i])
                out[44 + i, k] = math.sqrt(max(WPm[3 + i, 3 + i], 0.0))
            out[41, k] = out[40, k]
            out[47, k] = out[46, k]
            if nxm >= 9:
                out[41, k] = math.exp(WXm[7])
                out[42, k] = math.exp(WXm[8])
                out[47, k] = math.sqrt(max(WPm[7, 7], 0.0))
                out[48, k] = math.sqrt(max(WPm[8, 8], 0.0))
        out[43, k] = S[_S_DRAG_TIME]
        # carried to the next sample
        if in_domain:  # outside it, what the detectors said last holds for the wind filter
            # the flag, up throughout the release window, drops with the detectors armed: the contact
            # has ended as for a release (the wind re-acquires, the estimate restarts)
            full = int(S[41]) > n_rel  # the window has all its rows
            if (fp[63] > 0.5 and wind_mode and armed and S[21] > 0.5 and not fused and t >= S[43] and full
                    and _obs_flagged_rows(HIST) == n_rel + 1):
                _obs_contact_ended(S, WP, t, fp)
            # a flag rises, down throughout the window before: the wind goes back to its value
            # restore_wind_lookback before (what the filter learnt from the contact's first samples is
            # undone); the contact estimate follows at the next wind update (restore_pending)
            if (fp[64] > 0.5 and wind_mode and S[21] < 0.5 and fused and full and t >= S[43]
                    and _obs_flagged_rows(HIST) == 0):
                # the row restore_wind_lookback samples back (the oldest is n_rel back)
                hd = (int(S[42]) + n_rel - int(fp[65])) % HIST.shape[0]
                for i in range(3):
                    WX[i] = HIST[hd, 14 + i]
                S[47] = 1.0
            S[21] = 1.0 if fused else 0.0
        S[23] = t
        S[33] = 1.0 if usable else 0.0
        S[35] = 1.0
        S[36] = t_raw
        if held:
            for i in range(4):
                S[37 + i] = h_q[i]
            for i in range(3):
                S[53 + i] = h_gyr[i]
        else:
            for i in range(4):
                S[37 + i] = Q[k, i]
            for i in range(3):
                S[53 + i] = GYR[k, i]
        counts[8] += coasting
        counts[9] += not valid
        counts[10] += saturated
        counts[11] += not model_valid

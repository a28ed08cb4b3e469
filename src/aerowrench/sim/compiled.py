"""The closed loop compiled: plant, sensors, observer and controller in one numba call per batch.

:func:`simulate_compiled` flies the run :func:`aerowrench.sim.harness.simulate` flies, in one compiled
kernel (:func:`closed_loop`), and gives the same log and metrics (tests/sim/test_compiled_loop.py
checks every column to 1e-9 on every estimator, with and without wind, with a push and sensor
faults). :func:`simulate_batch` flies ``N`` such runs -- different seeds, disturbances, winds,
vehicles -- in one call, the kernel running over a leading vehicle axis (slices of it on threads):
each vehicle's log and metrics are those of its own single run.

The harness stays the readable reference; the kernel is the same loop written out:

- **plant**: the built-in rigid body (:class:`~aerowrench.plant.dynamics.RigidBodyPlant`, with or
  without its aerodynamics) through its own kernels, :func:`aerowrench.kernels.rk4_integrate` and
  :func:`aerowrench.kernels.plant_aero_truth_batch`; the truth a control step starts from (specific
  force, contact split, aerodynamic wrench, rotor powers) as :meth:`RigidBodyPlant.observe` gives it;
- **sensors**: :class:`~aerowrench.sensors.SensorModel` with its noise drawn up front from the run's
  seeded streams (:meth:`SensorModel.draw`: the same numbers the harness draws sample by sample),
  the telemetry's sample-and-hold, then the injected :class:`~aerowrench.sensors.SensorFault` s;
- **observer**: :func:`aerowrench.kernels.observer_run`, the compiled chain of
  :meth:`aerowrench.observer.Observer.step`, one sample per control step, its parameters and state
  those of :meth:`Observer.run` (one configuration);
- **controller**: :func:`controller_kernel`, the tracking controller and allocation of
  :func:`aerowrench.control.tracking.controller_step` (tests compare the two to 1e-12), which
  :class:`~aerowrench.control.tracking.TrackingController` also runs for one vehicle: the harness
  and the kernel fly the same controller code.

A run compiles when its plant is the built-in one (default, or a :class:`RigidBodyPlant` given), it
keeps no physics log, has no contact localisation and its observer compiles
(:attr:`Observer.compiled_reason`); :func:`compiled_reason` says why not, and the caller takes the
Python path.

Numba's on-disk cache checks only this file: a kernel here keeps the kernels of
:mod:`aerowrench.kernels` it was compiled with. On import the module compares the source of
:mod:`aerowrench.kernels` with the one its cache was built on and drops the cache when it changed.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

from .. import kernels as _k
from .._memo import IdentityMemo, Memo
from ..kernels import observer_run, plant_aero_truth_batch, quat_to_rotmat9, rk4_integrate

__all__ = ["closed_loop", "controller_kernel", "controller_params", "compiled_reason", "simulate_compiled",
           "simulate_batch", "log_layout"]

#: sensor channels, in the observer's order (:data:`aerowrench.kernels.OBS_CHANNELS`)
_CH = {"acc": 0, "gyro": 1, "omega": 2, "pos": 3, "vel": 4, "att": 5, "power": 6}
_KINDS = {"nan": 0, "dropout": 1, "spike": 2, "stuck": 3}
#: compile-time constants of the observer kernel's layouts
_PREV_Q = _k.OBS_STATE["prev_q"]
_PREV_GYRO = _k.OBS_STATE["prev_gyro"]
_VALID = _k.OBS_OUT["valid"]
_OBS_N = _k.OBS_OUT_SIZE
#: slots of the packed parameters
_VP = ("mass", "g", "k_f", "k_m", "tau_up", "tau_down", "omega_min", "omega_max", "cd_area", "rho",
       "inv_2rhoA", "k_inflow", "inflow_torque", "eta", "p_idle", "dt_physics", "dt_control", "has_aero")
_CP = ("mass", "g", "kp", "kp_y", "kp_z", "kv", "kv_y", "kv_z", "kR", "kR_y", "kR_z", "kw", "kw_y", "kw_z",
       "compensate_force", "compensate_torque", "tan_max_tilt", "min_lift", "omega_min", "omega_max")


def log_layout(n: int) -> dict[str, slice]:
    """Where each quantity sits in a row of the kernel's output ``OUT`` (B, K, width) for ``n`` rotors."""
    return dict(_layout(n))


@functools.lru_cache(maxsize=32)
def _layout(n: int) -> dict[str, slice]:
    """:func:`log_layout` made once per rotor count (shared: not to be changed)."""
    parts = [("x", 13), ("omega", n), ("f_ext_W", 3), ("m_ext_B", 3), ("f_contact_W", 3),
             ("m_contact_B", 3), ("f_aero_W", 3), ("m_aero_B", 3), ("power", n), ("aero_power", n),
             ("meas_acc_B", 3), ("meas_gyro_B", 3), ("meas_p_W", 3), ("meas_v_W", 3), ("meas_q_WB", 4),
             ("meas_omega", n), ("meas_power", n), ("cmd_thrust", 1), ("cmd_m_B", 3), ("cmd_omega", n),
             ("cmd_compensating", 1), ("obs", _k.OBS_OUT_SIZE)]
    out, i = {}, 0
    for name, w in parts:
        out[name] = slice(i, i + w)
        i += w
    out["width"] = slice(0, i)
    return out


# ------------------------------------------------------------------------------------ kernels
@nb.njit(cache=True)
def controller_kernel(p_d, v_d, a_d, yaw_d, p_W, v_W, q_WB, w_B, f_hat_W, m_hat_B, cp, J, Ainv, out_m,
                      out_om):
    """:func:`aerowrench.control.tracking.controller_step` for one vehicle, compiled.

    ``cp``: the packed gains and model (:data:`_CP`), ``J`` (3, 3) the model's inertia, ``Ainv``
    (n, 4) its allocation inverse. Writes the torque (3,) N·m into ``out_m`` and the rotor
    commands (n,) rad/s after allocation and saturation into ``out_om``; returns the thrust (N).
    """
    m, g = cp[0], cp[1]
    f = np.empty(3)
    for i in range(3):
        f[i] = m * (a_d[i] - cp[5 + i] * (v_W[i] - v_d[i]) - cp[2 + i] * (p_W[i] - p_d[i]))
    f[2] -= m * g
    if cp[14] > 0.5:
        for i in range(3):
            f[i] = f[i] - f_hat_W[i]
    lift = max(-f[2], cp[17] * m * g)
    h = math.sqrt(f[0] * f[0] + f[1] * f[1])
    h_max = lift * cp[16]
    scale = h_max / max(h, 1e-12) if h > h_max else 1.0
    f[0] *= scale
    f[1] *= scale
    f[2] = -lift
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotmat9(q_WB[0], q_WB[1], q_WB[2], q_WB[3])
    thrust = max(-(f[0] * r02 + f[1] * r12 + f[2] * r22), 0.0)
    nf = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    b30, b31, b32 = -f[0] / nf, -f[1] / nf, -f[2] / nf
    c0, c1 = math.cos(yaw_d), math.sin(yaw_d)
    b20, b21, b22 = b31 * 0.0 - b32 * c1, b32 * c0 - b30 * 0.0, b30 * c1 - b31 * c0
    nb2 = math.sqrt(b20 * b20 + b21 * b21 + b22 * b22)
    b20, b21, b22 = b20 / nb2, b21 / nb2, b22 / nb2
    b10, b11, b12 = b21 * b32 - b22 * b31, b22 * b30 - b20 * b32, b20 * b31 - b21 * b30
    # E = R_dᵀ R, R_d = [b1 b2 b3] (columns); e_R = ½ vee(E - Eᵀ)
    Rd = ((b10, b20, b30), (b11, b21, b31), (b12, b22, b32))
    R = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            E[i, j] = Rd[0][i] * R[0][j] + Rd[1][i] * R[1][j] + Rd[2][i] * R[2][j]
    e0 = 0.5 * (E[2, 1] - E[1, 2])
    e1 = 0.5 * (E[0, 2] - E[2, 0])
    e2 = 0.5 * (E[1, 0] - E[0, 1])
    e = (e0, e1, e2)
    u = np.empty(3)
    for i in range(3):
        u[i] = -cp[8 + i] * e[i] - cp[11 + i] * w_B[i]
    wx, wy, wz = w_B[0], w_B[1], w_B[2]
    Jw0 = J[0, 0] * wx + J[0, 1] * wy + J[0, 2] * wz
    Jw1 = J[1, 0] * wx + J[1, 1] * wy + J[1, 2] * wz
    Jw2 = J[2, 0] * wx + J[2, 1] * wy + J[2, 2] * wz
    cr = (wy * Jw2 - wz * Jw1, wz * Jw0 - wx * Jw2, wx * Jw1 - wy * Jw0)
    for i in range(3):
        out_m[i] = J[i, 0] * u[0] + J[i, 1] * u[1] + J[i, 2] * u[2] + cr[i]
        if cp[15] > 0.5:
            out_m[i] = out_m[i] - m_hat_B[i]
    # allocation with saturation (aerowrench.vehicle.allocate): yaw scaled down first, then clipped
    lo, hi = cp[18] * cp[18], cp[19] * cp[19]
    n = Ainv.shape[0]
    sat = False
    for i in range(n):
        base = thrust * Ainv[i, 0] + (out_m[0] * Ainv[i, 1] + out_m[1] * Ainv[i, 2])
        w2 = base + out_m[2] * Ainv[i, 3]
        out_om[i] = w2
        if w2 < lo or w2 > hi:
            sat = True
    if sat:
        s = math.inf
        for i in range(n):
            base = thrust * Ainv[i, 0] + (out_m[0] * Ainv[i, 1] + out_m[1] * Ainv[i, 2])
            yaw = out_m[2] * Ainv[i, 3]
            if yaw > 0:
                s = min(s, (hi - base) / yaw)
            elif yaw < 0:
                s = min(s, (lo - base) / yaw)
        s = min(max(s, 0.0), 1.0)
        for i in range(n):
            base = thrust * Ainv[i, 0] + (out_m[0] * Ainv[i, 1] + out_m[1] * Ainv[i, 2])
            out_om[i] = base + s * (out_m[2] * Ainv[i, 3])
    for i in range(n):
        out_om[i] = math.sqrt(min(max(out_om[i], lo), hi))
    return thrust


@nb.njit(cache=True, inline="always")
def _sample_hold(x, held, t, t_held, rate):
    """Telemetry at ``rate`` (Hz): a fresh sample ``x`` is kept when a period has passed since the
    held one (time ``t_held``, NaN: none yet), else ``x`` is replaced by the held values; returns the
    held sample's time (:meth:`aerowrench.sensors.SensorModel.measure`'s hold)."""
    if t_held != t_held or t - t_held >= 1.0 / rate - 1e-9:
        for i in range(x.shape[0]):
            held[i] = x[i]
        return t
    for i in range(x.shape[0]):
        x[i] = held[i]
    return t_held


@nb.njit(cache=True)
def _point_wrench(q, Fw, Fb, Pb, Mb, mask, use_mask, f_out, m_out):
    """:func:`aerowrench.plant.dynamics.external_wrench` of one sample (``mask``: the forces counted)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotmat9(q[0], q[1], q[2], q[3])
    sw0 = sw1 = sw2 = 0.0
    sb0 = sb1 = sb2 = 0.0
    m0 = m1 = m2 = 0.0
    for d in range(Fw.shape[0]):
        if use_mask and not mask[d]:
            continue
        a0, a1, a2 = Fw[d, 0], Fw[d, 1], Fw[d, 2]
        c0, c1, c2 = Fb[d, 0], Fb[d, 1], Fb[d, 2]
        sw0 += a0
        sw1 += a1
        sw2 += a2
        sb0 += c0
        sb1 += c1
        sb2 += c2
        i0 = r00 * a0 + r10 * a1 + r20 * a2 + c0
        i1 = r01 * a0 + r11 * a1 + r21 * a2 + c1
        i2 = r02 * a0 + r12 * a1 + r22 * a2 + c2
        p0, p1, p2 = Pb[d, 0], Pb[d, 1], Pb[d, 2]
        m0 += p1 * i2 - p2 * i1
        m1 += p2 * i0 - p0 * i2
        m2 += p0 * i1 - p1 * i0
    f_out[0] = sw0 + (r00 * sb0 + r01 * sb1 + r02 * sb2)
    f_out[1] = sw1 + (r10 * sb0 + r11 * sb1 + r12 * sb2)
    f_out[2] = sw2 + (r20 * sb0 + r21 * sb1 + r22 * sb2)
    m_out[0] = m0 + Mb[0]
    m_out[1] = m1 + Mb[1]
    m_out[2] = m2 + Mb[2]


@nb.njit(cache=True)
def _log_blocks(O, f_dst, f_src, b_dst, b_src, FB, BB, i_con, i_ext, i_aero, flags):
    """A compiled run's log blocks from its kernel output ``O`` (K, width), in one pass.

    ``FB[f_dst[j]] = O[:, f_src[j]]``, ``BB[b_dst[j]] = O[:, b_src[j]] > 0.5``; ``flags`` (2, K):
    whether the contact wrench (six columns from ``i_con``) and the wrench not from the plant's
    aerodynamics (from ``i_ext``, less the six from ``i_aero`` where ``i_aero`` >= 0) has an entry
    above 1e-9 in magnitude (NaN: not above).
    """
    K = O.shape[0]
    # a transpose, in tiles of 8 output rows: each block row then receives one cache line per tile
    # (column by column, a long flight's output is read from memory once per column; row by row,
    # the block rows, a multiple of 4 KiB apart, evict each other from the cache)
    for k0 in range(0, K, 8):
        k1 = min(k0 + 8, K)
        for j in range(f_dst.shape[0]):
            d, c = f_dst[j], f_src[j]
            for k in range(k0, k1):
                FB[d, k] = O[k, c]
        for j in range(b_dst.shape[0]):
            d, c = b_dst[j], b_src[j]
            for k in range(k0, k1):
                BB[d, k] = O[k, c] > 0.5
    for k in range(K):
        on_c = False
        on_d = False
        for i in range(6):
            if abs(O[k, i_con + i]) > 1e-9:
                on_c = True
            w = O[k, i_ext + i] - O[k, i_aero + i] if i_aero >= 0 else O[k, i_ext + i]
            if abs(w) > 1e-9:
                on_d = True
        flags[0, k] = on_c
        flags[1, k] = on_d


@nb.njit(cache=True)
def _one(b, K, S, X, OMG, VI, VP, VJ, VJI, VR, VS, VA, VD, FW, FB, PB, MB, MC, ISC, WIND, NZ, PNZ, SP,
         FCH, FKIND, FFAC, FACT, RP, RV, RA, RYAW, CP, CJ, CAI, KIND, WMODE, METHOD, PTEST, NEEDS, NEEDS_ALL,
         FP, OJ, OA, INFO, VAR0, SIGF, ORPOS, NIT, OS, WX, WP, LH, LT, LV, HIST, COUNTS, OUT, max_it_step,
         max_it_obs):
    """Vehicle ``b`` of :func:`closed_loop`, all ``K`` control steps."""
    n = OMG.shape[1]
    vp = VP[b]
    sp = SP[b]
    mass, g = vp[0], vp[1]
    dtp, dtc = vp[15], vp[16]
    has_aero = vp[17] > 0.5
    has_pw = has_aero
    inflow_torque = vp[12] > 0.5
    perfect = sp[16] > 0.5
    # output offsets (log_layout)
    o_om = 13
    o_f = 13 + n
    o_pw = o_f + 18
    o_ma = o_pw + 2 * n
    o_mom = o_ma + 16
    o_cmd = o_mom + 2 * n
    o_obs = o_cmd + 5 + n
    # buffers
    xb = X[b:b + 1]
    ob = OMG[b:b + 1]
    vib = VI[b:b + 1]
    fW = np.empty(3)
    mB = np.empty(3)
    fc = np.empty(3)
    mc = np.empty(3)
    T1 = np.empty((1, n))
    v1 = np.empty((1, n))
    Vc1 = np.empty((1, n))
    a1 = np.zeros((1, 6))
    tA = np.empty(1)
    tDT = np.empty(1)
    mACC = np.empty((1, 3))
    mGYR = np.empty((1, 3))
    mOM = np.empty((1, n))
    mPOS = np.empty((1, 3))
    mVEL = np.empty((1, 3))
    mQ = np.empty((1, 4))
    mPW = np.zeros((1, n))
    orig = np.zeros((7, max(4, n)))
    nF = FCH.shape[1]
    stuck = np.zeros((max(nF, 1), max(4, n)))
    stuck_has = np.zeros(max(nF, 1), dtype=np.bool_)
    held_om = np.empty(n)
    held_pw = np.empty(n)
    held_om_t = math.nan
    held_pw_t = math.nan
    obuf = np.empty((_OBS_N, 1))
    m_cmd = np.empty(3)
    om_cmd = np.empty(n)
    cmd2 = np.empty((1, n))
    f_comp = np.empty(3)
    m_comp = np.empty(3)
    hp = np.empty(3)
    hv = np.empty(3)
    hq = np.empty(4)
    hg = np.empty(3)
    truth_pw = np.zeros(n)
    empty_x = np.empty((1, 0, 13))
    empty_o = np.empty((1, 0, n))
    A = VA[b]
    for k in range(K):
        t = k * dtc
        row = OUT[b, k]
        x = xb[0]
        om = ob[0]
        # ---- the truth now (RigidBodyPlant.observe)
        q = x[6:10]
        _point_wrench(q, FW[b, k, 0], FB[b, k, 0], PB[b], MB[b, k, 0], ISC[b], False, fW, mB)
        any_c = False
        for d in range(ISC.shape[1]):
            if ISC[b, d]:
                any_c = True
        if any_c:
            _point_wrench(q, FW[b, k, 0], FB[b, k, 0], PB[b], MC[b, k, 0], ISC[b], True, fc, mc)
        else:
            for i in range(3):
                fc[i] = 0.0
                mc[i] = MC[b, k, 0, i]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotmat9(x[6], x[7], x[8], x[9])
        tm0 = 0.0
        for i in range(n):
            tm0 += om[i] * om[i] * A[0, i]
        if has_aero:
            plant_aero_truth_batch(xb, ob, WIND[b, k, 0:1], VR[b], VS[b], vp[2], VD[b], vp[8], vp[9], vp[10],
                                   vp[11], inflow_torque, vib[0], max_it_obs, T1, v1, Vc1, a1)
            for i in range(3):
                row[o_f + 12 + i] = a1[0, i]
                row[o_f + 15 + i] = a1[0, 3 + i]
                fW[i] = fW[i] + a1[0, i]
                mB[i] = mB[i] + a1[0, 3 + i]
            for i in range(n):
                Pa = T1[0, i] * (v1[0, i] + Vc1[0, i])
                truth_pw[i] = max(Pa, 0.0) / vp[13] + vp[14]
                row[o_pw + i] = truth_pw[i]
                row[o_pw + n + i] = Pa
        else:
            for i in range(6):
                row[o_f + 12 + i] = 0.0
        acc0 = (0.0 + (r00 * fW[0] + r10 * fW[1] + r20 * fW[2])) / mass
        acc1 = (0.0 + (r01 * fW[0] + r11 * fW[1] + r21 * fW[2])) / mass
        acc2 = (-tm0 + (r02 * fW[0] + r12 * fW[1] + r22 * fW[2])) / mass
        for i in range(13):
            row[i] = x[i]
        for i in range(n):
            row[o_om + i] = om[i]
        for i in range(3):
            row[o_f + i] = fW[i]
            row[o_f + 3 + i] = mB[i]
            row[o_f + 6 + i] = fc[i]
            row[o_f + 9 + i] = mc[i]
        # ---- the measurements (SensorModel.measure, noise drawn up front)
        nz = NZ[b, k]
        if perfect:
            for i in range(3):
                mACC[0, i] = (acc0, acc1, acc2)[i]
                mGYR[0, i] = x[10 + i]
                mPOS[0, i] = x[i]
                mVEL[0, i] = x[3 + i]
            for i in range(4):
                mQ[0, i] = x[6 + i]
            for i in range(n):
                mOM[0, i] = om[i]
                mPW[0, i] = truth_pw[i]
        else:
            accs = (acc0, acc1, acc2)
            for i in range(3):
                mACC[0, i] = accs[i] + sp[i] + sp[6] * nz[i]
                mGYR[0, i] = x[10 + i] + sp[3 + i] + sp[7] * nz[3 + i]
                mPOS[0, i] = x[i] + sp[9] * nz[6 + i]
                mVEL[0, i] = x[3 + i] + sp[10] * nz[9 + i]
            p0, p1, p2 = sp[11] * nz[12], sp[11] * nz[13], sp[11] * nz[14]
            ang = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
            half = 0.5 * ang
            kk = math.sin(half) / ang if ang > 1e-12 else 0.5
            e0, e1, e2, e3 = math.cos(half), kk * p0, kk * p1, kk * p2
            a0, a1_, a2, a3 = x[6], x[7], x[8], x[9]
            mQ[0, 0] = a0 * e0 - a1_ * e1 - a2 * e2 - a3 * e3
            mQ[0, 1] = a0 * e1 + a1_ * e0 + a2 * e3 - a3 * e2
            mQ[0, 2] = a0 * e2 - a1_ * e3 + a2 * e0 + a3 * e1
            mQ[0, 3] = a0 * e3 + a1_ * e2 - a2 * e1 + a3 * e0
            for i in range(n):
                mOM[0, i] = om[i] + sp[8] * nz[15 + i]
                if has_pw:
                    P = truth_pw[i]
                    sd = math.sqrt((sp[12] * P) ** 2 + sp[13] ** 2)
                    mPW[0, i] = P + sd * PNZ[b, k, i]
        # telemetry sample-and-hold
        if sp[14] > 0:
            held_om_t = _sample_hold(mOM[0], held_om, t, held_om_t, sp[14])
        if has_pw and sp[15] > 0:
            held_pw_t = _sample_hold(mPW[0], held_pw, t, held_pw_t, sp[15])
        # injected faults (aerowrench.sensors.apply_faults): each reads the sample as measured
        if nF > 0:
            for i in range(3):
                orig[0, i] = mACC[0, i]
                orig[1, i] = mGYR[0, i]
                orig[3, i] = mPOS[0, i]
                orig[4, i] = mVEL[0, i]
            for i in range(4):
                orig[5, i] = mQ[0, i]
            for i in range(n):
                orig[2, i] = mOM[0, i]
                orig[6, i] = mPW[0, i]
            for j in range(nF):
                ch = FCH[b, j]
                if ch == 6 and not has_pw:
                    continue
                if not FACT[b, k, j]:
                    stuck_has[j] = False
                    continue
                if ch == 0:
                    dst = mACC[0]
                elif ch == 1:
                    dst = mGYR[0]
                elif ch == 2:
                    dst = mOM[0]
                elif ch == 3:
                    dst = mPOS[0]
                elif ch == 4:
                    dst = mVEL[0]
                elif ch == 5:
                    dst = mQ[0]
                else:
                    dst = mPW[0]
                kind = FKIND[b, j]
                if kind == 3 and not stuck_has[j]:
                    stuck_has[j] = True
                    for i in range(dst.shape[0]):
                        stuck[j, i] = orig[ch, i]
                for i in range(dst.shape[0]):
                    if kind <= 1:
                        dst[i] = math.nan
                    elif kind == 2:
                        dst[i] = orig[ch, i] * FFAC[b, j]
                    else:
                        dst[i] = stuck[j, i]
        for i in range(3):
            row[o_ma + i] = mACC[0, i]
            row[o_ma + 3 + i] = mGYR[0, i]
            row[o_ma + 6 + i] = mPOS[0, i]
            row[o_ma + 9 + i] = mVEL[0, i]
        for i in range(4):
            row[o_ma + 12 + i] = mQ[0, i]
        for i in range(n):
            row[o_mom + i] = mOM[0, i]
            row[o_mom + n + i] = mPW[0, i]
        # ---- the observer: one sample of the compiled chain
        tA[0] = t
        tDT[0] = dtc
        observer_run(tA, tDT, mACC, mGYR, mOM, mPOS, mVEL, mQ, mPW, has_pw, KIND[b], WMODE[b], METHOD[b],
                     PTEST[b], NEEDS[b], NEEDS_ALL[b], FP[b], OJ[b], OA[b], INFO[b], VAR0[b], SIGF[b],
                     ORPOS[b], NIT[b], OS[b], WX[b], WP[b], LH[b], LT[b], LV[b], HIST[b], COUNTS[b], obuf)
        for i in range(obuf.shape[0]):
            row[o_obs + i] = obuf[i, 0]
        # the measurement the observer accepted (rejected channels held), which the controller flies on
        held = True
        for c in (0, 1, 2, 4, 5):
            if NEEDS_ALL[b, c] and not LH[b, c]:
                held = False
        S = OS[b]
        for i in range(3):
            hg[i] = S[_PREV_GYRO + i] if held else mGYR[0, i]  # over a dropout: from the attitude
            hp[i] = LV[b, 3, i] if (held and LH[b, 3]) else mPOS[0, i]
            hv[i] = LV[b, 4, i] if (held and LH[b, 4]) else mVEL[0, i]
        for i in range(4):
            hq[i] = S[_PREV_Q + i]
        valid = obuf[_VALID, 0] > 0.5
        for i in range(3):
            f_comp[i] = obuf[i, 0] if valid else 0.0
            m_comp[i] = obuf[3 + i, 0] if valid else 0.0
        # ---- the controller
        T = controller_kernel(RP[b, k], RV[b, k], RA[b, k], RYAW[b, k], hp, hv, hq, hg, f_comp, m_comp, CP[b],
                              CJ[b], CAI[b], m_cmd, om_cmd)
        row[o_cmd] = T
        for i in range(3):
            row[o_cmd + 1 + i] = m_cmd[i]
        for i in range(n):
            row[o_cmd + 4 + i] = om_cmd[i]
            cmd2[0, i] = min(max(om_cmd[i], vp[6]), vp[7])
        row[o_cmd + 4 + n] = 1.0 if valid else 0.0
        # ---- the plant over the control period, the command held
        if has_aero:
            rk4_integrate(xb, ob, cmd2, dtp, mass, g, VJ[b], VJI[b], vp[2], vp[3], VR[b], VS[b], vp[4], vp[5],
                          FW[b, k:k + 1], FB[b, k:k + 1], PB[b], MB[b, k:k + 1], WIND[b, k:k + 1], VD[b],
                          vp[8], vp[9], vp[10], vp[11], inflow_torque, vib, max_it_step, empty_x, empty_o)
        else:
            rk4_integrate(xb, ob, cmd2, dtp, mass, g, VJ[b], VJI[b], vp[2], vp[3], VR[b], VS[b], vp[4], vp[5],
                          FW[b, k:k + 1], FB[b, k:k + 1], PB[b], MB[b, k:k + 1], None, VD[b], vp[8],
                          vp[9], vp[10], vp[11], inflow_torque, vib, max_it_step, empty_x, empty_o)


@nb.njit(cache=True, nogil=True)
def closed_loop(K, S, X, OMG, VI, VP, VJ, VJI, VR, VS, VA, VD, FW, FB, PB, MB, MC, ISC, WIND, NZ, PNZ, SP,
                FCH, FKIND, FFAC, FACT, RP, RV, RA, RYAW, CP, CJ, CAI, KIND, WMODE, METHOD, PTEST, NEEDS,
                NEEDS_ALL, FP, OJ, OA, INFO, VAR0, SIGF, ORPOS, NIT, OS, WX, WP, LH, LT, LV, HIST, COUNTS,
                OUT, max_it_step, max_it_obs):
    """``B`` closed-loop runs of ``K`` control steps (``S`` physics steps each), one per vehicle.

    The kernel releases the GIL: :func:`simulate_batch` runs slices of the vehicle axis on threads
    (no OpenMP, so processes may fork after it).

    Every array has the vehicle axis first. Plant: state ``X`` (B, 13), rotor speeds ``OMG`` (B, n),
    induced velocities ``VI`` (B, n) (updated in place); parameters ``VP`` (B, :data:`_VP`), inertia
    ``VJ``/``VJI`` (B, 3, 3), rotors ``VR`` (B, n, 3), spins ``VS`` (B, n), allocation ``VA`` (B, 4, n),
    rotor drag ``VD`` (B, 3); disturbances ``FW``/``FB`` (B, K, S, D, 3) N at ``PB`` (B, D, 3) m, torques
    ``MB``/``MC`` (total, contact) (B, K, S, 3), contact mask ``ISC`` (B, D); wind ``WIND`` (B, K, S, 3)
    m/s (read where ``VP`` says the plant has aerodynamics; one compiled kernel serves both).
    Sensors: white noise ``NZ`` (B, K, 15 + n), power noise ``PNZ`` (B, K, n),
    figures ``SP`` (B, 17); faults ``FCH``/``FKIND``/``FFAC`` (B, F), active ``FACT`` (B, K, F).
    Reference ``RP``/``RV``/``RA`` (B, K, 3), ``RYAW`` (B, K); controller ``CP`` (B, :data:`_CP`),
    ``CJ`` (B, 3, 3), ``CAI`` (B, n, 4). Observer: the arguments of :func:`observer_run` per vehicle.
    Output ``OUT`` (B, K, width) (:func:`log_layout`).
    """
    for b in range(X.shape[0]):
        _one(b, K, S, X, OMG, VI, VP, VJ, VJI, VR, VS, VA, VD, FW, FB, PB, MB, MC, ISC, WIND, NZ, PNZ, SP,
             FCH, FKIND, FFAC, FACT, RP, RV, RA, RYAW, CP, CJ, CAI, KIND, WMODE, METHOD, PTEST, NEEDS,
             NEEDS_ALL, FP, OJ, OA, INFO, VAR0, SIGF, ORPOS, NIT, OS, WX, WP, LH, LT, LV, HIST, COUNTS, OUT,
             max_it_step, max_it_obs)


# ------------------------------------------------------------------------- cache dependency
def _sync_cache() -> None:
    """Drop this module's numba cache when :mod:`aerowrench.kernels` changed since it was written."""
    src = Path(_k.__file__).read_bytes() + Path(__file__).read_bytes()
    digest = hashlib.sha1(src).hexdigest()
    cache = getattr(closed_loop, "_cache", None)
    try:
        stamp = Path(cache.cache_path) / "compiled.kernels-sha1"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for fn in (closed_loop, _one, controller_kernel, _point_wrench):
            c = getattr(fn, "_cache", None)
            if c is not None:
                c.flush()
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except (AttributeError, OSError, TypeError):
        pass  # no cache to keep in step (caching off, or a read-only install): nothing stale either


_sync_cache()


# ------------------------------------------------------------------------------ Python side
def controller_params(vehicle, gains) -> np.ndarray:
    """The packed model and gains (:data:`_CP`) :func:`controller_kernel` reads."""
    g = gains
    return np.array([vehicle.mass, vehicle.g, *g.kp, *g.kv, *g.kR, *g.kw, float(g.compensate_force),
                     float(g.compensate_torque), math.tan(g.max_tilt), g.min_lift, vehicle.omega_min,
                     vehicle.omega_max], dtype=float)


def compiled_reason(config=None, plant=None) -> str | None:
    """Why a run with these settings takes the Python path; None: it compiles.

    (The observer's own reason, :attr:`aerowrench.observer.Observer.compiled_reason`, is checked
    once it is built.)
    """
    from ..plant.dynamics import RigidBodyPlant

    if plant is not None and type(plant) is not RigidBodyPlant:
        return f"the plant {getattr(plant, 'name', type(plant).__name__)!r} is not the built-in one"
    if config is not None and config.log_physics:
        return "the physics log (log_physics) is kept by the Python path"
    if config is not None and config.observer.localisation is not None:
        return "contact localisation (a particle filter) runs in Python"
    return None


#: noise covariances of the detectors' calibration already made in this process, by its inputs
_CALIBRATIONS = Memo(32)


@dataclass
class _Run:
    """One run made ready for the kernel: its arrays (no vehicle axis) and what rebuilds its result."""

    arrays: dict
    key: tuple
    meta: dict


def _prepare(vehicle, trajectory, disturbances=(), config=None, *, estimator_vehicle=None, plant=None,
             noise_covariance=None, wind=None, aero=None, aero_model=None, progress=None):
    """The arrays of one run, sampled exactly as :func:`aerowrench.sim.harness.simulate` samples them;
    or the reason (str) it takes the Python path."""
    from ..observer import Observer
    from ..plant.dynamics import MAX_ITER_OBSERVE, MAX_ITER_STEP
    from ..sensors import SensorModel
    from .harness import SimConfig, _share_derived, sample_run

    cfg = config or SimConfig()
    reason = compiled_reason(cfg, plant)
    if reason is not None:
        return reason
    model = estimator_vehicle or vehicle
    _share_derived(model)
    r = sample_run(vehicle, trajectory, disturbances, cfg, plant, aero, wind)
    plant, dist, K, S, t_ctrl = r.plant, r.dist, r.K, r.S, r.t_ctrl
    ref_p, ref_v, ref_a, ref_yaw = r.ref
    F_W, F_B, M_B, M_c, W, x0, om0 = r.F_W, r.F_B, r.M_B, r.M_c, r.W, r.x0, r.om0
    pv, pa = plant.params, plant.aero
    n, dtc, D = vehicle.n_rotors, cfg.dt_control, F_W.shape[2]
    sensors = SensorModel(cfg.sensors, n, seed=cfg.seed)
    ocfg = cfg.observer
    # the detectors' noise calibration is a deterministic function of these: done once per process
    ckey = None if noise_covariance is not None else repr((ocfg, model, cfg.sensors, dtc))
    known = None if ckey is None else _CALIBRATIONS.peek(ckey)
    if known is not None:
        noise_covariance = known.copy()
    observer = Observer(ocfg, model, dt=dtc, sensors=cfg.sensors, noise_covariance=noise_covariance,
                        aero_model=aero_model)
    if ckey is not None and known is None:
        _CALIBRATIONS.put(ckey, observer.noise_covariance.copy())
    if observer.compiled_reason is not None:
        return observer.compiled_reason
    white, pnoise = sensors.draw(K)
    sp = cfg.sensors
    std = sp.sample_std(dtc)
    SP = np.array([*sensors.acc_bias, *sensors.gyro_bias, std["acc"], std["gyro"], std["omega"], std["pos"],
                   std["vel"], std["att"], sp.power_noise_rel, sp.power_noise_abs, sp.omega_rate_hz,
                   sp.power_rate_hz, float(sp.is_perfect)])
    if pa is not None:
        from ..plant.dynamics import _aero_args

        drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque = _aero_args(pv, pa)
        eta, p_idle = pa.motor.eta, pa.motor.p_idle
        vi0 = np.abs(om0) * math.sqrt(pv.k_f / (2.0 * pa.rho * pv.rotor_area))
    else:
        drag, cd_area, rho, inv_2rhoA, k_inflow, inflow_torque, eta, p_idle = np.zeros(3), 0, 0, 0, 0, 0, 1, 0
        vi0 = np.zeros(n)
    VP = np.array([pv.mass, pv.g, pv.k_f, pv.k_m, pv.tau_motor_up, pv.tau_motor_down, pv.omega_min,
                   pv.omega_max, cd_area, rho, inv_2rhoA, k_inflow, float(inflow_torque), eta, p_idle,
                   plant.dt, dtc, float(pa is not None)], dtype=float)
    CP = controller_params(model, cfg.controller_gains)
    faults = tuple(cfg.faults)
    kc, ks = observer._kernel_config(), observer._kernel_state()
    a = dict(
        X=x0.astype(float), OMG=np.asarray(om0, float), VI=vi0, VP=VP, VJ=np.asarray(pv.J, float),
        VJI=np.asarray(pv.J_inv, float), VR=np.asarray(pv.r_B, float), VS=np.asarray(pv.spin, float),
        VA=np.asarray(pv.allocation_matrix, float), VD=np.asarray(drag, float), FW=F_W, FB=F_B,
        PB=np.asarray(dist.P_B, float).reshape(D, 3), MB=M_B, MC=M_c, ISC=np.asarray(dist.is_contact, bool),
        WIND=W, NZ=white, PNZ=pnoise, SP=SP,
        FCH=np.array([_CH[f.channel] for f in faults], np.int64),
        FKIND=np.array([_KINDS[f.kind] for f in faults], np.int64),
        FFAC=np.array([float(f.factor) for f in faults]),
        FACT=(np.array([[f.active(t, dtc) for f in faults] for t in t_ctrl], bool).reshape(K, len(faults))
              if faults else np.zeros((K, 0), bool)),
        RP=np.asarray(ref_p, float), RV=np.asarray(ref_v, float), RA=np.asarray(ref_a, float),
        RYAW=np.asarray(ref_yaw, float), CP=CP, CJ=np.asarray(model.J, float),
        CAI=np.asarray(model.allocation_pinv, float),
        KIND=np.int64(kc["kind"]), WMODE=np.bool_(kc["wind_mode"]), METHOD=np.int64(kc["method"]),
        PTEST=np.bool_(kc["power_test"]), NEEDS=kc["needs"], NEEDS_ALL=kc["needs_all"], FP=kc["fp"],
        OJ=kc["J"], OA=kc["A"], INFO=kc["info"], VAR0=kc["var0"], SIGF=kc["sig_f"], ORPOS=kc["rpos"],
        NIT=np.int64(kc["nit"]), OS=ks["S"].copy(), WX=ks["WX"].copy(), WP=ks["WP"].copy(),
        LH=ks["last_has"].copy(), LT=ks["last_t"].copy(), LV=ks["last_val"].copy(), HIST=ks["HIST"].copy(),
        COUNTS=np.zeros(12, np.int64))
    key = (n, K, S, pa is not None, a["HIST"].shape[0], a["LV"].shape[1], a["FP"].shape[0])
    # what the harness flags at each control step's first physics step (a sum of magnitudes > 0)
    # (sums of magnitudes: > 0 where a term is > 0 and none is NaN, however they are summed; the
    # inputs zero by construction add nothing and are left out, here and when stacked)
    frames = [f.frame for f in dist.forces]
    zero = {name for name, z in (("WIND", wind is None), ("MB", not dist.torques), ("MC", not dist.torques),
                                 ("FW", "W" not in frames), ("FB", all(fr == "W" for fr in frames))) if z}
    is_contact = np.asarray(dist.is_contact, bool)
    F0W, F0B = F_W[:, 0], F_B[:, 0]

    def magnitude(terms):
        total = np.zeros(K)
        for name, x in terms:
            if name not in zero:
                total = total + np.abs(x).sum(tuple(range(1, x.ndim)))
        return total

    forces = magnitude((("FW", F0W), ("FB", F0B)))
    any_dist = (forces + magnitude((("MB", M_B[:, 0]), ("WIND", W[:, 0])))) > 0
    if is_contact.all():  # every point a contact (or none at all): the same forces
        contact_forces = forces
    else:
        contact_forces = magnitude((("FW", F0W[:, is_contact]), ("FB", F0B[:, is_contact])))
    contact_on = (contact_forces + magnitude((("MC", M_c[:, 0]),))) > 0
    meta = dict(cfg=cfg, vehicle=vehicle, plant=plant, observer=observer, dist=dist, t=t_ctrl, W0=W[:, 0],
                contact_on=contact_on, any_dist=any_dist, has_power=pa is not None, zero=zero,
                max_it=(MAX_ITER_STEP, MAX_ITER_OBSERVE), progress=progress)
    return _Run(a, key, meta)


#: the kernel's array arguments, in order (scalars K, S and the iteration counts around them)
_ARGS = ("X", "OMG", "VI", "VP", "VJ", "VJI", "VR", "VS", "VA", "VD", "FW", "FB", "PB", "MB", "MC", "ISC",
         "WIND", "NZ", "PNZ", "SP", "FCH", "FKIND", "FFAC", "FACT", "RP", "RV", "RA", "RYAW", "CP", "CJ",
         "CAI", "KIND", "WMODE", "METHOD", "PTEST", "NEEDS", "NEEDS_ALL", "FP", "OJ", "OA", "INFO", "VAR0",
         "SIGF", "ORPOS", "NIT", "OS", "WX", "WP", "LH", "LT", "LV", "HIST", "COUNTS")


#: the per-physics-step inputs (B, K, S, ...), the large ones
_SPARSE = frozenset({"FW", "FB", "MB", "MC", "WIND"})


def _stack(runs: list[_Run]) -> dict:
    """The runs' arrays with a leading vehicle axis (disturbance points and faults padded, inactive)."""
    D = max(r.arrays["PB"].shape[0] for r in runs)
    F = max(r.arrays["FCH"].shape[0] for r in runs)
    pad = set()  # the arrays some run has fewer disturbance points or faults in
    if any(r.arrays["PB"].shape[0] < D for r in runs):
        pad.update(("FW", "FB", "PB", "ISC"))
    if any(r.arrays["FCH"].shape[0] < F for r in runs):
        pad.update(("FCH", "FKIND", "FFAC", "FACT"))
    out = {}
    if len(runs) == 1:  # one run: its own arrays, with the vehicle axis as a view (only read-only ones
        # copied: the kernel compiles once per argument type, and a read-only array is a type of its own)
        return {name: np.require(runs[0].arrays[name][None], requirements=("C", "W")) for name in _ARGS}
    for name in _ARGS:
        if name not in pad:
            parts = [r.arrays[name] for r in runs]
        else:
            parts = [_padded(name, r.arrays[name], D, F) for r in runs]
        if name in _SPARSE:  # often all zero (calm air, no torque, no body force): only the others copied
            arr = np.zeros((len(parts),) + parts[0].shape, dtype=parts[0].dtype)
            for i, v in enumerate(parts):
                if name not in runs[i].meta.get("zero", ()) and v.any():
                    arr[i] = v
            out[name] = arr
        else:
            out[name] = np.ascontiguousarray(np.stack(parts))
    return out


def _padded(name: str, v: np.ndarray, D: int, F: int) -> np.ndarray:
    """A run's array ``name`` padded to ``D`` disturbance points and ``F`` faults (inactive)."""
    if name in ("FW", "FB") and v.shape[2] < D:
        return np.concatenate([v, np.zeros(v.shape[:2] + (D - v.shape[2], 3))], axis=2)
    if name == "PB" and v.shape[0] < D:
        return np.concatenate([v, np.zeros((D - v.shape[0], 3))])
    if name == "ISC" and v.shape[0] < D:
        return np.concatenate([v, np.zeros(D - v.shape[0], bool)])
    if name in ("FCH", "FKIND", "FFAC") and v.shape[0] < F:
        return np.concatenate([v, np.zeros(F - v.shape[0], v.dtype)])
    if name == "FACT" and v.shape[1] < F:
        return np.concatenate([v, np.zeros((v.shape[0], F - v.shape[1]), bool)], axis=1)
    return v


def _run_group(runs: list[_Run], threads: int = 1) -> tuple[dict, np.ndarray, float]:
    """Kernel calls for runs of one shape, the vehicles split over ``threads`` threads:
    (stacked arrays after the run, OUT, wall seconds)."""
    a = _stack(runs)
    n, K, S = runs[0].key[:3]
    B = len(runs)
    OUT = np.empty((B, K, _layout(n)["width"].stop))
    it_step, it_obs = runs[0].meta["max_it"]
    cuts = np.linspace(0, B, min(max(1, threads), B) + 1).astype(int)

    def part(lo, hi):
        closed_loop(K, S, *[a[k][lo:hi] for k in _ARGS], OUT[lo:hi], it_step, it_obs)

    t0 = time.perf_counter()
    if len(cuts) == 2:
        part(0, B)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(len(cuts) - 1) as ex:  # numba compiles once, under its own lock
            list(ex.map(part, cuts[:-1], cuts[1:]))
    return a, OUT, time.perf_counter() - t0


@dataclass(frozen=True)
class _LogColumns:
    """Where each column of a compiled run's log comes from (one per rotor count, power, wind, detectors).

    The log is two blocks, floats (F, K) and booleans (B, K), one row per column: ``f_dst`` rows of
    the float block are the kernel's output columns ``f_src`` (``b_dst``/``b_src``: the booleans,
    output > 0.5); ``extra`` names the rows filled otherwise (time, wind, reference, truth flags,
    thresholds) and ``obs_contact`` the output column of the observer's contact flag.
    """

    columns: tuple
    index: object
    float_at: np.ndarray
    bool_at: np.ndarray
    float_names: tuple
    bool_names: tuple
    f_dst: np.ndarray
    f_src: np.ndarray
    b_dst: np.ndarray
    b_src: np.ndarray
    extra: dict


_LOG_COLUMNS: dict = {}


def _log_columns(n: int, has_power: bool, wind_mode: bool, detectors: tuple,
                 adapt: bool = False) -> _LogColumns:
    """The :class:`_LogColumns` of a log (made once per layout, shared by the runs that have it)."""
    key = (n, has_power, wind_mode, detectors, adapt)
    lay = _LOG_COLUMNS.get(key)
    if lay is not None:
        return lay
    import pandas as pd

    from ..kernels import OBS_OUT
    from . import schema

    cols = (schema.columns(n, optional=has_power, localisation=False, wind=wind_mode, adapt=adapt)
            + [c for d in detectors for c in schema.detector_columns(d)])
    L = _layout(n)
    o_obs = L["obs"].start
    src: dict[str, int] = {}  # float column -> output column
    bsrc: dict[str, int] = {}  # boolean column -> output column (> 0.5)

    def at(base, start, comps):
        for j, c in enumerate(schema.expand(base, comps, n)):
            src[c] = start + j

    X3, XQ, R = schema.XYZ, schema.WXYZ, "rotors"
    for base, off, comps in (("true_p_W", 0, X3), ("true_v_W", 3, X3), ("true_q_WB", 6, XQ),
                             ("true_w_B", 10, X3)):
        at(base, L["x"].start + off, comps)
    at("true_omega", L["omega"].start, R)
    for base in ("f_ext_W", "m_ext_B", "f_contact_W", "m_contact_B", "f_aero_W", "m_aero_B"):
        at(f"true_{base}", L[base].start, X3)
    at("true_power", L["power"].start, R)
    at("true_aero_power", L["aero_power"].start, R)
    for base in ("meas_acc_B", "meas_gyro_B", "meas_p_W", "meas_v_W", "cmd_m_B"):
        at(base, L[base].start, X3)
    at("meas_q_WB", L["meas_q_WB"].start, XQ)
    for base in ("meas_omega", "meas_power", "cmd_omega"):
        at(base, L[base].start, R)
    src["cmd_thrust"] = L["cmd_thrust"].start
    bsrc["cmd_compensating"] = L["cmd_compensating"].start
    for base in ("f_ext_W", "m_ext_B", "wind_W", "f_aero_W", "m_aero_B", "f_contact_W", "m_contact_B"):
        at(f"est_{base}", o_obs + OBS_OUT[base], X3)
    for base in ("valid", "saturated", "model_valid"):
        bsrc[f"est_{base}"] = o_obs + OBS_OUT[base]
    if adapt:
        at("est_model_scale", o_obs + OBS_OUT["model_scale"], schema.MODEL_TERMS)
        at("est_model_scale_std", o_obs + OBS_OUT["model_scale_std"], schema.MODEL_TERMS)
        src["est_drag_learnt"] = o_obs + OBS_OUT["drag_learnt"]
    for d in detectors:
        key_ = "contact" if d == "contact" else f"{d}_flag"
        bsrc[f"det_{d}_flag"] = o_obs + OBS_OUT[key_]
        if d != "contact":
            src[f"det_{d}_stat"] = o_obs + OBS_OUT[f"{d}_stat"]
    bool_cols = {"true_contact", "true_disturbed", *bsrc}
    float_names = tuple(c for c in cols if c not in bool_cols)
    bool_names = tuple(c for c in cols if c in bool_cols)
    pos = {c: i for i, c in enumerate(cols)}
    frow = {c: i for i, c in enumerate(float_names)}
    brow = {c: i for i, c in enumerate(bool_names)}
    f_pairs = [(frow[c], src[c]) for c in float_names if c in src]
    b_pairs = [(brow[c], bsrc[c]) for c in bool_names if c in bsrc]
    extra = {c: frow[c] for c in float_names if c not in src}
    extra.update((c, brow[c]) for c in ("true_contact", "true_disturbed"))
    for base in ("true_wind_W", "ref_p_W", "ref_v_W", "ref_a_W"):
        extra[base] = [frow[c] for c in schema.expand(base, X3, n)]
    extra["obs_contact"] = o_obs + OBS_OUT["contact"]
    lay = _LogColumns(
        columns=tuple(cols), index=pd.Index(cols), float_at=np.array([pos[c] for c in float_names], np.intp),
        bool_at=np.array([pos[c] for c in bool_names], np.intp), float_names=float_names,
        bool_names=bool_names, f_dst=np.array([p[0] for p in f_pairs], np.intp),
        f_src=np.array([p[1] for p in f_pairs], np.intp),
        b_dst=np.array([p[0] for p in b_pairs], np.intp), b_src=np.array([p[1] for p in b_pairs], np.intp),
        extra=extra)
    _LOG_COLUMNS[key] = lay
    return lay


#: observer configurations with the run's sensor noise, by the (frozen) settings they are made of
_OBSERVER_CONFIGS = IdentityMemo()


def _observer_config(ocfg, sensors):
    """``info["observer_config"]`` of a run as the harness gives it (one frozen object per settings)."""
    if ocfg.noise is not None:
        return ocfg
    from .harness import _noise_spec

    return _OBSERVER_CONFIGS.get((ocfg, sensors), lambda: ocfg.updated(noise=_noise_spec(sensors)))


def _result(run: _Run, OUT: np.ndarray, a: dict, b: int, wall: float):
    """The :class:`~aerowrench.sim.harness.SimResult` of vehicle ``b`` of a kernel call."""
    from ..kernels import OBS_OUT
    from . import schema
    from .harness import SimResult
    from .metrics import compute_metrics

    m = run.meta
    cfg, observer, vehicle, dist = m["cfg"], m["observer"], m["vehicle"], m["dist"]
    n = vehicle.n_rotors
    has_power = m["has_power"]
    wind_mode = observer.wind_estimator is not None
    lay = _log_columns(n, has_power, wind_mode, tuple(observer.detector_names),
                       wind_mode and observer.wind_estimator.adapting)
    O = OUT[b]
    K = O.shape[0]
    OT = O.T
    FB = np.empty((len(lay.float_at), K))
    BB = np.empty((len(lay.bool_at), K), dtype=bool)
    L = _layout(n)
    # force and torque side by side in the layout (f_*_W then m_*_B): six columns at a time; with the
    # aerodynamic plant the disturbances' part is the external wrench less the aerodynamic one
    flags = np.empty((2, K), dtype=bool)
    _log_blocks(O, lay.f_dst, lay.f_src, lay.b_dst, lay.b_src, FB, BB, L["f_contact_W"].start,
                L["f_ext_W"].start, L["f_aero_W"].start if has_power else -1, flags)
    e = lay.extra
    FB[e["t"]] = m["t"]
    FB[e["true_wind_W"]] = m["W0"].T
    for base, key in (("ref_p_W", "RP"), ("ref_v_W", "RV"), ("ref_a_W", "RA")):
        FB[e[base]] = run.arrays[key].T
    FB[e["ref_yaw"]] = run.arrays["RYAW"]
    BB[e["true_contact"]] = m["contact_on"] | flags[0]
    BB[e["true_disturbed"]] = m["any_dist"] | flags[1]
    thr = observer._thresholds()
    for d in observer.detector_names:
        if d == "contact":
            FB[e["det_contact_stat"]] = OT[e["obs_contact"]] > 0.5
            FB[e["det_contact_threshold"]] = 0.5
        else:
            FB[e[f"det_{d}_threshold"]] = float(thr[d])
    columns = dict(zip(lay.float_names, FB, strict=True))
    columns.update(zip(lay.bool_names, BB, strict=True))
    log = schema.frame_from_blocks(lay.index, FB, lay.float_at, BB, lay.bool_at)
    # the observer's counts and state, as Observer.run keeps them
    observer._add_counts(a["COUNTS"][b])
    ks = observer._kernel_state()
    for name, key in (("S", "OS"), ("WX", "WX"), ("WP", "WP"), ("last_has", "LH"), ("last_t", "LT"),
                      ("last_val", "LV"), ("HIST", "HIST")):
        ks[name][...] = a[key][b]
    plant = m["plant"]
    plant.x[0], plant.omega[0] = a["X"][b], a["OMG"][b]
    if plant.aero is not None:
        plant.v_induced[0] = a["VI"][b]
    ocfg = cfg.observer
    info = {
        "wall_time_s": wall,
        "steps": K,
        "substeps": cfg.substeps,
        "onsets": dist.onsets(),
        "contact_onsets": dist.onsets("contact"),
        "estimator": ocfg.estimator,
        "vehicle": vehicle.name,
        "plant": plant.name,
        "chi2_threshold": observer.chi2_threshold,
        "discrimination": wind_mode,
        "observer": observer.describe(),
        "observer_config": _observer_config(ocfg, cfg.sensors),
        "compiled": True,
    }
    # the vector columns the metrics read, as (K, 3) arrays straight from the kernel's output
    o_obs = L["obs"].start

    def vec3(start):
        return np.ascontiguousarray(O[:, start:start + 3])

    vectors = {"true_f_ext_W": vec3(L["f_ext_W"].start), "true_m_ext_B": vec3(L["m_ext_B"].start),
               "est_f_ext_W": vec3(o_obs + OBS_OUT["f_ext_W"]),
               "est_m_ext_B": vec3(o_obs + OBS_OUT["m_ext_B"]), "true_p_W": vec3(L["x"].start),
               "ref_p_W": np.ascontiguousarray(run.arrays["RP"], dtype=float)}
    if wind_mode:
        vectors.update(true_wind_W=np.ascontiguousarray(m["W0"], dtype=float),
                       est_wind_W=vec3(o_obs + OBS_OUT["wind_W"]),
                       true_f_contact_W=vec3(L["f_contact_W"].start),
                       est_f_contact_W=vec3(o_obs + OBS_OUT["f_contact_W"]))
    metrics = compute_metrics(columns, cfg, info, _vectors=vectors)
    metrics.update(observer.stats())
    if m["progress"] is not None:
        m["progress"](1.0)
    return SimResult(log, metrics, None, info)


def simulate_compiled(vehicle, trajectory, disturbances=(), config=None, **kw):
    """:func:`aerowrench.sim.harness.simulate` through the compiled kernel.

    Same arguments and result; raises :class:`~aerowrench.errors.ParameterError` (argument
    ``compiled``) where the run does not compile (:func:`compiled_reason`; the observer's
    :attr:`~aerowrench.observer.Observer.compiled_reason`). ``info["wall_time_s"]`` is the kernel's.
    """
    from ..errors import ParameterError

    run = _prepare(vehicle, trajectory, disturbances, config, **kw)
    if isinstance(run, str):
        raise ParameterError("compiled", f"this run takes the Python path: {run}")
    a, OUT, wall = _run_group([run])
    return _result(run, OUT, a, 0, wall)


def simulate_batch(runs, *, max_batch: int = 256, threads: int | None = 1) -> list:
    """Many closed-loop runs in few compiled calls: one :class:`SimResult` per run, in order.

    Parameters
    ----------
    runs : sequence of dict
        The keyword arguments of :func:`aerowrench.sim.harness.simulate` per run (``vehicle``,
        ``trajectory`` required; ``disturbances``, ``config``, ``estimator_vehicle``, ``plant``,
        ``noise_covariance``, ``wind``, ``aero``, ``aero_model`` optional): different seeds,
        disturbances, winds, vehicles (parameter perturbations, e.g. ``dataclasses.replace``).
    max_batch : int
        Runs prepared and flown at a time (bounds the memory of the sampled inputs and the logs).
        The runs go in chunks of at most ``max_batch`` (of about a sixteenth of the runs, at least 8,
        where that is fewer): while one chunk flies, the next one is prepared and the previous one's
        logs and metrics are made (the sampled inputs of two chunks are held at a time).
    threads : int or None
        Threads the vehicles of a kernel call are split over (the kernel releases the GIL); None:
        one per core. While logs and metrics are being made on the calling thread, the kernel
        takes one thread fewer, unless the calling thread has been waiting for it.

    Returns
    -------
    list of SimResult
        Each the result of its own single run (logs and metrics equal to :func:`simulate`'s with
        ``compiled=True``); runs of one shape (rotor count, steps, aerodynamics, observer window)
        share a kernel call, its vehicles split over ``threads``. A run that does not compile
        (:func:`compiled_reason`) runs on the Python path, with ``info["compiled_reason"]``.
        ``info["wall_time_s"]`` is its share of the kernel call's wall time.
    """
    from concurrent.futures import ThreadPoolExecutor

    from .harness import simulate

    results: list = [None] * len(runs)
    n_threads = threads or os.cpu_count() or 1
    step = max(1, min(int(max_batch), max(8, -(-len(runs) // 16))))

    def prepare(lo: int, hi: int) -> dict:
        groups: dict = {}
        for i in range(lo, hi):
            kw = dict(runs[i])
            vehicle, trajectory = kw.pop("vehicle"), kw.pop("trajectory")
            dist, cfg = kw.pop("disturbances", ()), kw.pop("config", None)
            r = _prepare(vehicle, trajectory, dist, cfg, **kw)
            if isinstance(r, str):
                res = simulate(vehicle, trajectory, dist, cfg, **kw)
                res.info["compiled_reason"] = r
                results[i] = res
            else:
                groups.setdefault(r.key, []).append((i, r))
        return groups

    def finish(flying: list) -> float:
        """The results of a flown chunk; returns the seconds spent waiting for its kernel calls."""
        waited = 0.0
        for fut, members in flying:
            t0 = time.perf_counter()
            a, OUT, wall = fut.result()
            waited += time.perf_counter() - t0
            for b, (i, r) in enumerate(members):
                results[i] = _result(r, OUT, a, b, wall / len(members))
        return waited

    # a pipeline: the kernel flies a chunk on its threads while this thread prepares the next chunk
    # and makes the logs and metrics of the previous one (numpy and pandas, under the GIL). The
    # kernel leaves this thread a core of its own (threads - 1) unless this thread waits for it.
    k_threads = n_threads
    with ThreadPoolExecutor(1) as ex:
        flying: list = []
        for lo in range(0, len(runs), step):
            groups = prepare(lo, min(lo + step, len(runs)))
            new = [(ex.submit(_run_group, [r for _, r in members], k_threads), members)
                   for members in groups.values()]
            if flying and n_threads > 1:
                k_threads = n_threads if finish(flying) > 1e-3 else n_threads - 1
            else:
                finish(flying)
            flying = new
        finish(flying)
    return results

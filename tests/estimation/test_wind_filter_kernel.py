"""The wind filter's compiled step (aerowrench.kernels.wind_ekf_step) against its numpy transcription.

The kernel solves the model's inflow at the seven airspeeds of a step side by side and writes its
small linear algebra out by hand; the transcription below is the textbook EKF step with numpy's
solvers, on the same model (est_model, itself checked against its numpy transcription in
test_wind_estimation.py).
"""

import math

import numpy as np
import pytest

from aerowrench import kernels
from aerowrench.aero.model import INFLOW_NEWTON, EstimatorAeroModel
from aerowrench.estimation.wind import WindEstimatorParams, resolve_params
from aerowrench.experiments.scenarios import models_dir
from aerowrench.rotations import quat_to_rotmat

MODEL = EstimatorAeroModel.load(models_dir() / "seed.aero.npz")
RPOS = np.ascontiguousarray(MODEL.rotor_positions, float)


def _model(w, v, d_xy, cd_area, eta, k_inflow=None, rotor=None):
    f, m, P = np.empty(3), np.empty(3), np.empty(len(w))
    mo = MODEL
    kernels.est_model(np.asarray(w, float), np.asarray(v, float), mo.k_f, mo.rho, mo.rotor_area, RPOS, d_xy,
                      mo.d_z, cd_area, mo.k_inflow if k_inflow is None else k_inflow, eta, mo.p_idle,
                      INFLOW_NEWTON, f, m, P, rotor)
    return f, m, P


def numpy_hub_torque(w, wb, v, d_xy, k_inflow):
    """The torque of the hub velocities ``wb × r_i`` to first order (kernels._est_rotation_torque's
    documentation): each rotor's thrust change through the implicit derivative of its Glauert
    equation, and its rotor drag."""
    mo = MODEL
    c = 1.0 / (2.0 * mo.rho * mo.rotor_area)
    rot = np.empty((len(w), 4))
    _model(w, v, d_xy, mo.cd_area, mo.eta, k_inflow, rot)
    m = np.zeros(3)
    Vc, V2 = -v[2], v[0] ** 2 + v[1] ** 2
    for i, r in enumerate(RPOS):
        d = np.cross(wb, r)
        T, vi = rot[i, 0], rot[i, 2]
        a = k_inflow * abs(w[i])
        dT = 0.0
        if T > 0:
            u = Vc + vi
            S = math.sqrt(V2 + u * u)
            dg = S + vi * u / S + a * c  # d/dv_i of v_i S - T c, T = c0 - a v_i
            dv_dVc, dv_dV2 = -(vi * u / S + a * c) / dg, -(0.5 * vi / S) / dg
            dT = -a * (1 + dv_dVc) * (-d[2]) - a * dv_dV2 * 2 * (v[:2] @ d[:2])
        df = -abs(w[i]) * np.array([d_xy, d_xy, mo.d_z]) * d - np.array([0.0, 0.0, dT])
        m += np.cross(r, df)
    return m


def numpy_ekf_step(x, P, q, dt, R, v_W, w, Pm, use_p, fm, fk, use_f, sig_p, sig_f, rel_f, gate, kf_veh, qg,
                   bound, adapt, t_vz, sig_vz, v_drag, v_learn, v_hold=0.0, qd_factor=1.0, drag_adapt=True,
                   wb=None):
    """One predict + update of the wind EKF (kernels.wind_ekf_step's documentation), in numpy."""
    x, P = x.copy(), P.copy()
    mo = MODEL
    n, p = len(w), len(x) - 3
    nx = 3 + p
    split = p > 5  # the body drag scale and the inflow gain (entries 7, 8)
    va2 = float((v_W - x[:3]) @ (v_W - x[:3]))
    gs2 = v_W[0] ** 2 + v_W[1] ** 2
    drag_on = (split and adapt and drag_adapt and v_drag < math.inf and gs2 >= v_hold**2
               and v_drag**2 <= va2 <= v_learn**2)
    if drag_on:
        q = q * qd_factor
    if p > 3:  # the vertical wind's running mean
        a = -math.expm1(-dt / t_vz)
        A = np.eye(nx)
        A[6, 6], A[6, 2] = 1.0 - a, a
        x = A @ x
        P = A @ P @ A.T
    P[:3, :3] += np.eye(3) * q * dt
    for j in range(min(p, 3)):
        P[3 + j, 3 + j] += qg[j] * dt
    if split:
        P[7, 7] += qg[2] * dt
        P[8, 8] += qg[2] * dt
    gT, gP, sR = np.exp(x[3:6]) if p else (1.0, 1.0, 1.0)
    sB, kin = (np.exp(x[7]), mo.k_inflow * np.exp(x[8])) if split else (sR, mo.k_inflow)
    hold_d = (not drag_on) if split else (p > 3 and v_drag < math.inf and gs2 < v_hold**2)
    Tn = kf_veh * np.sum(w * w)
    vr = R.T @ (v_W - x[:3])
    dxy, cda, et = mo.d_xy * sR, mo.cd_area * sB, mo.eta / gP
    f0, _, P0 = _model(w, vr, dxy, cda, et, kin)
    h = 0.05
    Jv = np.empty((3 + n, 3))
    for j in range(3):
        vv = vr.copy()
        vv[j] += h
        fp, _, Pp = _model(w, vv, dxy, cda, et, kin)
        vv[j] -= 2 * h
        fn, _, Pn = _model(w, vv, dxy, cda, et, kin)
        Jv[:, j] = np.concatenate([fp - fn, Pp - Pn]) / (2 * h)
    H = np.zeros((3 + n, nx))
    H[:, :3] = -Jv @ R.T
    H[:3, :3] *= gT
    if p:
        H[:3, 3] = gT * f0
        H[2, 3] -= gT * Tn
        H[3:, 4] = P0 - mo.p_idle
        if vr @ vr >= v_drag**2 and not split:
            H[:3, 5] = gT * (f0 - _model(w, vr, 0.0, 0.0, et)[0])
        if vr @ vr >= v_drag**2 and split:
            H[:3, 5] = gT * (f0 - _model(w, vr, 0.0, cda, et, kin)[0])
            H[:3, 7] = gT * (f0 - _model(w, vr, dxy, 0.0, et, kin)[0])
            hl = 0.01
            fp, _, Pp = _model(w, vr, dxy, cda, et, kin * math.exp(hl))
            fn, _, Pn = _model(w, vr, dxy, cda, et, kin * math.exp(-hl))
            H[:, 8] = np.concatenate([gT * (fp - fn), Pp - Pn]) / (2 * hl)
    y = np.concatenate([fm - fk - gT * f0, Pm - P0])
    y[2] += (gT - 1.0) * Tn
    Rn = np.concatenate([sig_f**2 + (rel_f * np.abs(f0)) ** 2 + 1e-6, sig_p**2])
    S = H @ P @ H.T + np.diag(Rn)
    nis_f = y[:3] @ np.linalg.solve(S[:3, :3], y[:3])
    # against the wind alone (the known contact left in), and the contact test's: the smaller of the two
    nis_a = (y[:3] + fk) @ np.linalg.solve(S[:3, :3], y[:3] + fk) if np.any(fk) else nis_f
    nis_c = min(nis_f, nis_a)
    nis_p = y[3:] @ np.linalg.solve(S[3:, 3:], y[3:]) if use_p else 0.0
    force_in = use_f and nis_f < gate
    learn = p > 0 and adapt and force_in and vr @ vr <= v_learn**2
    rows = ([0, 1, 2] if force_in else []) + (list(range(3, 3 + n)) if use_p else [])
    Hs, ys, Rs = H[rows], y[rows], Rn[rows]
    if learn and p > 3 and dt > 0:
        e6 = np.zeros((1, nx))
        e6[0, 6] = 1.0
        Hs, ys, Rs = np.vstack([Hs, e6]), np.append(ys, -x[6]), np.append(Rs, sig_vz**2 * t_vz / dt)
    nis = 0.0
    if len(ys):
        Ss = Hs @ P @ Hs.T + np.diag(Rs)
        K = P @ Hs.T @ np.linalg.inv(Ss)
        held = (list(range(3, nx)) if (p and not learn) else
                [j for j in (5, 7, 8) if j < nx] if (p and hold_d) else [])
        if held:  # Schmidt: the gains (or the drag's) held, Joseph form
            K[held] = 0.0
            IKH = np.eye(nx) - K @ Hs
            x = x + K @ ys
            P = IKH @ P @ IKH.T + K @ np.diag(Rs) @ K.T
        else:
            x = x + K @ ys
            P = (np.eye(nx) - K @ Hs) @ P
        P = 0.5 * (P + P.T)
        nis = ys @ np.linalg.solve(Ss, ys)
    if p:
        x[3:6] = np.clip(x[3:6], -bound, bound)
        gT, gP, sR = np.exp(x[3:6])
        sB = sR
    if split:
        x[7:9] = np.clip(x[7:9], -bound[2], bound[2])
        sB, kin = np.exp(x[7]), mo.k_inflow * np.exp(x[8])
    if p:
        dxy, cda, et = mo.d_xy * sR, mo.cd_area * sB, mo.eta / gP
    vr = R.T @ (v_W - x[:3])
    f, m, _ = _model(w, vr, dxy, cda, et, kin)
    if wb is not None:
        m = m + numpy_hub_torque(w, wb, vr, dxy, kin)
    corr = R @ ((gT - 1.0) * (f - np.array([0.0, 0.0, Tn])))
    out = np.concatenate([[nis_a, nis, float(force_in)], R @ f + corr, m, [nis_p], corr, [nis_c],
                          [float(drag_on and learn)]])
    return x, P, out


@pytest.mark.parametrize("nx", [3, 7, 9])
def test_wind_ekf_step_matches_numpy_transcription(nx):
    """The wind alone (3 states), adapting (7), and learning the drag and inflow too (9: the
    identifying filter's form, its wind's process noise lowered while the drag learns, the drag held
    while the ground speed is low or outside its learning window), with and without the hub
    velocities of the body rates in the torque."""
    adapt = nx > 3
    pa = resolve_params(WindEstimatorParams(adapt=adapt, adapt_drag=nx == 9), MODEL)
    rng = np.random.default_rng(3)
    n = MODEL.n_rotors
    qg = np.array([pa.adapt_q, pa.adapt_q, pa.adapt_q_drag])
    bound = np.array([pa.adapt_bound, pa.adapt_bound, pa.adapt_bound_drag])
    sig_f = np.array([0.03, 0.03, 0.05])
    worst = 0.0
    drag_learnt = 0
    for trial in range(120):
        x = rng.normal(0.0, 3.0, nx)
        if adapt:
            x[3:6] = rng.normal(0.0, 0.1, 3)
            x[6] = rng.normal(0.0, 0.5)
        if nx == 9:
            x[7:9] = rng.normal(0.0, 0.1, 2)
        L = rng.normal(0.0, 0.3, (nx, nx))
        P = L @ L.T + 0.05 * np.eye(nx)
        qv = rng.normal(size=4)
        qv[1:] *= 0.3
        R = quat_to_rotmat(qv / np.linalg.norm(qv))
        w = 560.0 * (1.0 + rng.normal(0.0, 0.1, n))
        v_W, fm = rng.normal(0.0, 4.0, 3), rng.normal(0.0, 1.0, 3)
        fk = np.zeros(3) if trial % 4 == 0 else rng.normal(0.0, 1.0, 3)  # a contact taken as known
        Pm, sig_p = rng.uniform(5.0, 60.0, n), rng.uniform(0.2, 2.0, n)
        use_p, use_f, learn = bool(trial & 1), bool(trial & 2) or trial % 3 == 0, bool(trial & 4)
        dt = 0.0 if trial % 7 == 0 else 0.004
        gate = math.inf if trial % 5 == 0 else 12.0
        v_drag = 1.0 if trial % 3 == 0 or nx == 9 else math.inf
        wb = None if trial % 6 == 0 else rng.normal(0.0, 1.0, 3)
        opt = (2.0 if trial % 5 == 1 else 0.5, 0.01, trial % 8 != 3, wb)  # v_hold, qd_factor, drag_adapt
        args = (pa.q_wind, dt, R, v_W, w, Pm, use_p, fm, fk, use_f, sig_p, sig_f, pa.model_rel_force, gate)
        tail = (MODEL.k_f, qg, bound, learn, pa.adapt_vertical_window, pa.adapt_vertical_sigma, v_drag,
                pa.adapt_max_airspeed)
        xr, Pr, outr = numpy_ekf_step(x, P, *args, *tail, *opt)
        xk, Pk, outk = x.copy(), P.copy(), np.zeros(15)
        mo = MODEL
        kernels.wind_ekf_step(xk, Pk, *args, mo.k_f, mo.rho, mo.rotor_area, RPOS, mo.d_xy, mo.d_z, mo.cd_area,
                              mo.k_inflow, mo.eta, mo.p_idle, INFLOW_NEWTON, *tail, outk, None, *opt)
        assert outk[14] == outr[14]
        drag_learnt += int(outk[14])
        for got, ref in ((xk, xr), (Pk, Pr), (outk, outr)):
            # each vector / matrix relative to its largest entry (a covariance's small off-diagonal
            # entries are differences of large ones)
            worst = max(worst, float(np.max(np.abs(got - ref)) / np.max(np.abs(ref))))
    print(f"largest relative difference: {worst:.1e}; drag learnt in {drag_learnt} of 120")
    assert worst < 3e-12  # measured: 1.1e-12 (3 states), 1.1e-12 (7)
    if nx == 9:
        assert drag_learnt > 10  # the learning branch is exercised


def test_hub_velocity_torque_is_the_rotors_own_airspeeds_to_first_order():
    """The torque of the body rates (kernels._est_rotation_torque) against the model evaluated rotor
    by rotor at each hub's own airspeed ``v + w_B × r_i``, less the same at the CoM's airspeed: the
    first-order term's error falls as the rate squared, and it damps the rotation (the torque
    opposes the rates). Hover rotor speeds, 6 m/s of airspeed. Measured: relative error under
    1e-5 at 0.2 rad/s, 0.02-0.15 % at 2 rad/s (the yaw axis the largest); rolling at 2 rad/s,
    -0.0412 N·m both ways. Tolerances: 1e-4 and 0.5 %."""
    mo = MODEL
    w = np.full(mo.n_rotors, 560.0) * np.array([1.0, 1.02, 0.98, 1.01])[: mo.n_rotors]
    v = np.array([5.0, 3.0, -1.0])
    c = 1.0 / (2.0 * mo.rho * mo.rotor_area)

    def by_rotor(wb):
        m = np.zeros(3)
        for i, r in enumerate(RPOS):
            f1, m1, P1 = np.empty(3), np.empty(3), np.empty(1)
            f0, m0 = np.empty(3), np.empty(3)
            one = np.ascontiguousarray(r[None, :])
            for vv, ff, mm in ((v + np.cross(wb, r), f1, m1), (v, f0, m0)):
                kernels.est_model(w[i:i + 1], vv, mo.k_f, mo.rho, mo.rotor_area, one, mo.d_xy, mo.d_z, 0.0,
                                  mo.k_inflow, mo.eta, mo.p_idle, INFLOW_NEWTON, ff, mm, P1, None)
            m += m1 - m0
        return m

    def first_order(wb):
        VV = np.zeros((7, 3))
        VV[0] = v
        Lw = np.empty((6, 7 * mo.n_rotors))
        kernels._est_inflow_lockstep(w, VV, 1, mo.k_f, c, mo.k_inflow, INFLOW_NEWTON, Lw)
        m = np.zeros(3)
        kernels._est_rotation_torque(w, wb, v, RPOS, Lw, c, mo.d_xy, mo.d_z, m)
        return m

    for rate, tol in ((0.2, 1e-4), (2.0, 0.005)):
        for axis in np.eye(3):
            wb = rate * axis
            got, ref = first_order(wb), by_rotor(wb)
            assert np.linalg.norm(got - ref) <= tol * np.linalg.norm(ref)
            assert got @ wb < 0  # it damps the rotation
    np.testing.assert_allclose(first_order(np.zeros(3)), 0.0)
    # against the Python transcription of the same first-order term, to rounding
    wb = np.array([0.7, -1.1, 0.4])
    np.testing.assert_allclose(first_order(wb), numpy_hub_torque(w, wb, v, mo.d_xy, mo.k_inflow), rtol=1e-12)


def test_lockstep_inflow_is_the_model_to_the_last_bit():
    """The filter's side-by-side inflow solve gives est_model's numbers exactly, at every airspeed."""
    rng = np.random.default_rng(4)
    mo = MODEL
    c = 1.0 / (2.0 * mo.rho * mo.rotor_area)
    L = np.empty((6, 7 * mo.n_rotors))
    for _ in range(50):
        w = rng.uniform(0.0, 900.0, mo.n_rotors)
        VV = rng.normal(0.0, 6.0, (7, 3))
        kernels._est_inflow_lockstep(w, VV, 7, mo.k_f, c, mo.k_inflow, INFLOW_NEWTON, L)
        for k in range(7):
            f, m, P = np.empty(3), np.empty(3), np.empty(mo.n_rotors)
            kernels._est_model_solved(w, VV[k], L, k, mo.k_f, mo.rho, RPOS, mo.d_xy, mo.d_z, mo.cd_area,
                                      mo.eta, mo.p_idle, f, m, P)
            fr, mr, Pr = _model(w, VV[k], mo.d_xy, mo.cd_area, mo.eta)
            np.testing.assert_array_equal(np.concatenate([f, m, P]), np.concatenate([fr, mr, Pr]))
